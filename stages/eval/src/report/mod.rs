//! The evaluation report: the paper's figures as PNG files, `report.json` and a self-contained
//! `report.html`, written from an [`EvalResults`] and the images it refers to.
//!
//! Figures (named as in the paper):
//! - Fig. 1, `fig1_pick_heatmap_<i>.png`: the model's pick distribution over the current image, the
//!   goal beside it, and the chosen action;
//! - Fig. 2, `fig2_tsne.png`: a 2-D t-SNE embedding of image features with thumbnails at the points;
//! - Fig. 4, `fig4_distance_vs_step.png` (and `fig4_generalisation.png`): TPS-RPM distance per step;
//! - Fig. 5, `fig5_<shape>.png`: a demonstration above the robot's execution of it;
//! - Fig. 6, `fig6_knot_table.png`: knot-tying success per method.
//!
//! Plots are drawn with `plotters` into memory and encoded with `png`; text uses DejaVu Sans
//! embedded in the binary (the `dejavu` crate), so the report renders the same on a machine with no
//! system fonts. Every number a figure shows is read from the [`ReportJson`] that `report.json`
//! holds, so the figures and the JSON cannot disagree.

mod figures;
mod html;
mod pictures;
mod plots;
mod tsne;

use std::fs;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::results::{DrawnAction, EvalResults, ExecutionStrip, FeatureSample, PickHeatmap};

pub use tsne::tsne;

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

/// The files [`write_report`] wrote.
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

/// Why the report could not be written; each names the file and what to do about it.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("cannot create the report folder {path}: {source}; check that the path is writable and not a file")]
    CreateDir { path: PathBuf, source: std::io::Error },
    #[error("cannot write {path}: {source}; check the disk's free space and the folder's permissions")]
    Write { path: PathBuf, source: std::io::Error },
    #[error("cannot draw {path}: {message}; this is a bug in the report module, please report it with the input")]
    Draw { path: PathBuf, message: String },
    #[error("cannot encode {path} as PNG: {message}; the figure may be too large, try fewer panels")]
    Encode { path: PathBuf, message: String },
    #[error("cannot serialise the results into {path}: {source}")]
    Json { path: PathBuf, source: serde_json::Error },
    #[error(
        "the embedded font (DejaVu Sans) was rejected by plotters while drawing {path}; rebuild with an intact `dejavu` crate"
    )]
    Font { path: PathBuf },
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

/// Writes the figures, `report.json` and `report.html` into `out_dir` (created if missing).
///
/// Figures whose input is missing (no knot trials, fewer than [`MIN_TSNE_POINTS`] features, no
/// generalisation runs) are skipped and the HTML says so; that is not an error.
pub fn write_report(input: &ReportInput<'_>, out_dir: &Path) -> Result<ReportFiles, ReportError> {
    fs::create_dir_all(out_dir).map_err(|source| ReportError::CreateDir {
        path: out_dir.to_path_buf(),
        source,
    })?;
    let report = report_json(input);

    let json_path = out_dir.join("report.json");
    let json = serde_json::to_string_pretty(&report).map_err(|source| ReportError::Json {
        path: json_path.clone(),
        source,
    })?;
    write_file(&json_path, json.as_bytes())?;

    let rendered = figures::render_all(&report, input, out_dir)?;
    let mut figure_paths = Vec::with_capacity(rendered.figures.len());
    for fig in &rendered.figures {
        let path = out_dir.join(&fig.file);
        write_file(&path, &fig.png)?;
        figure_paths.push(path);
    }

    let html_path = out_dir.join("report.html");
    write_file(&html_path, html::render(&report, &rendered).as_bytes())?;
    Ok(ReportFiles {
        html: html_path,
        json: json_path,
        figures: figure_paths,
    })
}

/// Everything the figures draw besides pixels, gathered first so that the figures are drawn from
/// exactly what `report.json` holds.
fn report_json(input: &ReportInput<'_>) -> ReportJson {
    let heatmaps = input
        .heatmaps
        .iter()
        .map(|h| HeatmapRecord {
            title: h.title.clone(),
            pick_probs: h.pick_probs.clone(),
            chosen: h.chosen,
        })
        .collect();
    let files = figures::strip_file_names(input.strips.iter().map(|s| (s.shape.as_str(), s.method.as_str())));
    let strips = input
        .strips
        .iter()
        .zip(files)
        .map(|(s, file)| StripRecord {
            shape: s.shape.clone(),
            method: s.method.clone(),
            file,
            actions: s.actions.clone(),
        })
        .collect();
    ReportJson {
        results: input.results.clone(),
        tsne: embed_features(input),
        heatmaps,
        strips,
    }
}

/// Fig. 2's embedding, or none when there are too few features for one.
fn embed_features(input: &ReportInput<'_>) -> Vec<TsnePoint> {
    if input.features.len() < MIN_TSNE_POINTS {
        return Vec::new();
    }
    let points: Vec<Vec<f32>> = input.features.iter().map(|f| f.features.clone()).collect();
    let coords = tsne(&points, TSNE_PERPLEXITY, TSNE_ITERATIONS, input.tsne_seed);
    input
        .features
        .iter()
        .zip(coords)
        .map(|(f, [x, y])| TsnePoint {
            label: f.label.clone(),
            x,
            y,
        })
        .collect()
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<(), ReportError> {
    fs::write(path, bytes).map_err(|source| ReportError::Write {
        path: path.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests;
