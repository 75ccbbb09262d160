//! What the report is made of: its input, `report.json`'s records, the figures rendered in memory
//! and Fig. 2's constants. The figure modules, the HTML page and `write_report` (in `mod.rs`) all
//! read these types, so they live here, below all of them, and not in `mod.rs`, which calls those
//! modules: that would make each of them and `mod.rs` depend on each other.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::results::{DrawnAction, EvalResults, ExecutionStrip, FeatureSample, PickHeatmap};

/// Fewer features than this make a meaningless embedding: Fig. 2 is skipped.
pub const MIN_TSNE_POINTS: usize = 5;
/// t-SNE's perplexity for Fig. 2 (lowered automatically for few points).
pub const TSNE_PERPLEXITY: f64 = 30.0;
/// t-SNE's gradient-descent iterations for Fig. 2.
pub const TSNE_ITERATIONS: usize = 1000;

/// What the report is made from.
pub struct ReportInput<'a> {
    pub results: &'a EvalResults,
    /// Fig. 5, one per shape (maybe one per shape and method).
    pub strips: &'a [ExecutionStrip],
    /// Fig. 1.
    pub heatmaps: &'a [PickHeatmap],
    /// Fig. 2's input (embedded here with t-SNE); may be empty.
    pub features: &'a [FeatureSample],
    pub tsne_seed: u64,
}

/// The files [`write_report`](super::write_report) wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct ReportFiles {
    pub html: PathBuf,
    pub json: PathBuf,
    /// Every PNG written, in the order the HTML shows them.
    pub figures: Vec<PathBuf>,
}

/// The body of `report.json`: the results, the t-SNE embedding drawn in Fig. 2 and the numbers
/// drawn over Fig. 1's and Fig. 5's images (the images themselves are only in the PNGs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReportJson {
    pub results: EvalResults,
    /// One point per feature sample, in input order; empty when Fig. 2 was skipped.
    pub tsne: Vec<TsnePoint>,
    /// One per Fig. 1 heat map, in input order.
    pub heatmaps: Vec<HeatmapRecord>,
    /// One per Fig. 5 strip, in input order.
    pub strips: Vec<StripRecord>,
}

/// What Fig. 1 draws over its images.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HeatmapRecord {
    pub title: String,
    /// `PICK_GRID × PICK_GRID`, row-major from the top-left cell.
    pub pick_probs: Vec<f32>,
    pub chosen: DrawnAction,
}

/// What Fig. 5 draws over its images, and the figure's file name.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StripRecord {
    pub shape: String,
    pub method: String,
    pub file: String,
    pub actions: Vec<DrawnAction>,
}

/// One embedded feature sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TsnePoint {
    pub label: String,
    pub x: f64,
    pub y: f64,
}

/// A figure rendered in memory, before it is written and embedded.
pub(crate) struct Figure {
    pub file: String,
    pub title: String,
    pub png: Vec<u8>,
}

/// What the HTML needs besides the results: the figures and why others were skipped.
pub(crate) struct Rendered {
    pub figures: Vec<Figure>,
    /// Human-readable notes for figures that were not drawn (e.g. "no knot trials").
    pub skipped: Vec<String>,
}
