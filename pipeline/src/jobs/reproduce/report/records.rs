//! The report's records, as `report.json` holds them, and the names of the files it is written to.

use serde::{Deserialize, Serialize};

use crate::jobs::reproduce::models::{ActionError, SpatialModel, TrainedModel};
use crate::jobs::reproduce::plan::Plan;

pub const REPORT_FILE: &str = "report.json";
pub(super) const HTML_FILE: &str = "report.html";
pub(super) const FIGURE_FILE: &str = "learning_curve.png";

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReproduceReport {
    pub results: Results,
    pub stages: Vec<StageRecord>,
    /// The full run's goals, each decided from the results and stages, with why a missed
    /// one was missed where a ceiling says.
    pub goals: Vec<GoalCheck>,
}

/// One goal of the run and whether it was met.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GoalCheck {
    pub goal: String,
    /// `None` where the run holds nothing to decide it with.
    pub met: Option<bool>,
    pub sentence: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Results {
    pub plan: Plan,
    /// Every model, by training data, with its validation accuracy and imitation scores.
    pub learning_curve: Vec<CurvePoint>,
    /// Every method and ceiling of the evaluation.
    pub methods: Vec<MethodScores>,
    pub paper_fig6: Vec<PaperRow>,
    pub random_vs_active: Comparison,
    /// The spatial family's models by training data (empty in runs of the paper family alone).
    #[serde(default)]
    pub spatial_curve: Vec<SpatialModel>,
    /// Every model's decoded error on the validation pairs, both families in camera pixels,
    /// degrees and millimetres.
    #[serde(default)]
    pub decoded_error: Vec<DecodedErrorRow>,
}

/// One model's row of the decoded-error table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DecodedErrorRow {
    pub family: String,
    pub model: String,
    pub random_interactions: u64,
    pub active_interactions: u64,
    /// `None` for a model whose card predates the measure.
    pub error: Option<ActionError>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    pub model: TrainedModel,
    pub scores: MethodScores,
}

/// One method's final distances per shape and its knot result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MethodScores {
    pub method: String,
    pub ceiling: bool,
    pub shapes: Vec<FinalDistance>,
    pub knot: Option<KnotScore>,
}

/// Each run's distance after its own last step, over every demonstration of the shape.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FinalDistance {
    pub shape: String,
    pub runs: usize,
    pub mean_px: f64,
    pub std_px: f64,
    pub mean_mm: f64,
    pub std_mm: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KnotScore {
    pub successes: usize,
    pub trials: usize,
    pub interval95: [f64; 2],
    /// Of the successes, how many were pulled and how many of those held (the knot verdict's
    /// physical check; 0 in reports that predate it).
    #[serde(default)]
    pub pull_checked: usize,
    #[serde(default)]
    pub pull_held: usize,
}

/// A row of the paper's Fig. 6 and ours under the same condition.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PaperRow {
    pub condition: String,
    /// The paper's knot successes of 50, where it reported one.
    pub paper: Option<String>,
    pub method: String,
    pub ours: Option<KnotScore>,
}

/// The paper's open question: all-random against random plus active data at equal size.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Comparison {
    pub random: String,
    pub active: String,
    /// Per shape and measure, active minus random (negative: active is closer), with a 95 % interval.
    pub differences: Vec<Difference>,
    pub sentence: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Difference {
    pub measure: String,
    pub difference: f64,
    pub interval95: [f64; 2],
    /// The interval excludes zero.
    pub beyond_noise: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StageRecord {
    pub stage: String,
    pub wall_s: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub since_first_start_s: Option<f64>,
    pub bytes: u64,
}
