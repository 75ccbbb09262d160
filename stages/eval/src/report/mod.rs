//! The evaluation report: the paper's figures as PNG files, `report.json` and a self-contained
//! `report.html`, written from an [`EvalResults`](crate::results::EvalResults) and the images it refers to.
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

mod canvas;
mod error;
mod figures;
mod html;
mod learning;
mod pictures;
mod plots;
mod records;
mod tsne;

use std::fs;
use std::path::Path;

pub use error::ReportError;
pub use learning::{LearningPoint, learning_curve_figure};
pub use records::{
    HeatmapRecord, MIN_TSNE_POINTS, ReportFiles, ReportInput, ReportJson, StripRecord, TSNE_ITERATIONS,
    TSNE_PERPLEXITY, TsnePoint,
};
pub use tsne::tsne;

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
