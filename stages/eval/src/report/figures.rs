//! Rendering every figure into PNG bytes: which figures the input has data for, their order, file
//! names and titles. The drawing itself is in [`super::plots`] and [`super::pictures`], on the
//! canvas of [`super::canvas`].

use std::collections::HashMap;
use std::path::Path;

use super::canvas::register_font;
use super::error::ReportError;
use super::records::{Figure, MIN_TSNE_POINTS, Rendered, ReportInput, ReportJson};
use super::{pictures, plots};

/// Renders every figure the input has data for, in the paper's order (1, 2, 4, 5, 6).
pub(crate) fn render_all(
    report: &ReportJson,
    input: &ReportInput<'_>,
    out_dir: &Path,
) -> Result<Rendered, ReportError> {
    if !register_font() {
        return Err(ReportError::Font {
            path: out_dir.to_path_buf(),
        });
    }
    let mut out = Rendered {
        figures: Vec::new(),
        skipped: Vec::new(),
    };
    for (i, (record, heatmap)) in report.heatmaps.iter().zip(input.heatmaps).enumerate() {
        let file = format!("fig1_pick_heatmap_{i}.png");
        let png = pictures::pick_heatmap(&out_dir.join(&file), record, heatmap)?;
        out.figures.push(Figure {
            file,
            title: format!("Fig. 1: pick probabilities, {}", record.title),
            png,
        });
    }
    add_tsne(&mut out, report, input, out_dir)?;
    add_distance_curves(&mut out, report, out_dir)?;
    for (record, strip) in report.strips.iter().zip(input.strips) {
        let png = pictures::execution_strip(&out_dir.join(&record.file), record, strip)?;
        let title = format!("Fig. 5: shape {} imitated with {}", record.shape, record.method);
        out.figures.push(Figure {
            file: record.file.clone(),
            title,
            png,
        });
    }
    add_knot_table(&mut out, report, out_dir)?;
    Ok(out)
}

fn add_tsne(
    out: &mut Rendered,
    report: &ReportJson,
    input: &ReportInput<'_>,
    out_dir: &Path,
) -> Result<(), ReportError> {
    if report.tsne.is_empty() {
        out.skipped.push(format!(
            "Fig. 2 (t-SNE of image features) skipped: {} feature samples given, at least {} needed.",
            input.features.len(),
            MIN_TSNE_POINTS
        ));
        return Ok(());
    }
    let file = "fig2_tsne.png".to_string();
    let png = plots::tsne_thumbnails(&out_dir.join(&file), &report.tsne, input.features)?;
    out.figures.push(Figure {
        file,
        title: "Fig. 2: t-SNE of the model's image features".into(),
        png,
    });
    Ok(())
}

fn add_distance_curves(out: &mut Rendered, report: &ReportJson, out_dir: &Path) -> Result<(), ReportError> {
    let results = &report.results;
    if results.shapes.is_empty() {
        out.skipped
            .push("Fig. 4 (distance versus step) skipped: no shapes were evaluated.".into());
    } else {
        let file = "fig4_distance_vs_step.png".to_string();
        let rows = [plots::PanelRow {
            label: None,
            shapes: &results.shapes,
        }];
        let png = plots::distance_curves(&out_dir.join(&file), &rows, &results.methods)?;
        out.figures.push(Figure {
            file,
            title: "Fig. 4: TPS-RPM distance to the demonstration per step".into(),
            png,
        });
    }
    if results.generalisation.is_empty() {
        out.skipped
            .push("Generalisation figure skipped: no other rope or table was evaluated.".into());
        return Ok(());
    }
    let rows: Vec<plots::PanelRow<'_>> = results
        .generalisation
        .iter()
        .map(|g| plots::PanelRow {
            label: Some(&g.condition),
            shapes: &g.shapes,
        })
        .collect();
    let file = "fig4_generalisation.png".to_string();
    let png = plots::distance_curves(&out_dir.join(&file), &rows, &results.methods)?;
    out.figures.push(Figure {
        file,
        title: "Generalisation: distance per step on other ropes and tables".into(),
        png,
    });
    Ok(())
}

fn add_knot_table(out: &mut Rendered, report: &ReportJson, out_dir: &Path) -> Result<(), ReportError> {
    if report.results.knot.is_empty() {
        out.skipped
            .push("Fig. 6 (knot-tying success) skipped: no knot trials ran.".into());
        return Ok(());
    }
    let file = "fig6_knot_table.png".to_string();
    let png = plots::knot_table(&out_dir.join(&file), &report.results.knot)?;
    out.figures.push(Figure {
        file,
        title: "Fig. 6: knot-tying success per method".into(),
        png,
    });
    Ok(())
}

/// `fig5_<shape>.png`, or `fig5_<shape>_<method>.png` when several strips share a shape, with a
/// counter as the last resort; names are reduced to characters safe in any file system and URL.
pub(crate) fn strip_file_names<'a>(strips: impl Iterator<Item = (&'a str, &'a str)> + Clone) -> Vec<String> {
    let mut per_shape: HashMap<String, usize> = HashMap::new();
    for (shape, _) in strips.clone() {
        *per_shape.entry(safe_name(shape)).or_default() += 1;
    }
    let mut used: HashMap<String, usize> = HashMap::new();
    strips
        .map(|(shape, method)| {
            let shape = safe_name(shape);
            let stem = if per_shape[&shape] > 1 {
                format!("fig5_{shape}_{}", safe_name(method))
            } else {
                format!("fig5_{shape}")
            };
            let seen = used.entry(stem.clone()).or_default();
            *seen += 1;
            if *seen == 1 {
                format!("{stem}.png")
            } else {
                format!("{stem}_{seen}.png")
            }
        })
        .collect()
}

fn safe_name(s: &str) -> String {
    let name: String = s
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() || c == '-' { c } else { '_' })
        .collect();
    if name.is_empty() { "unnamed".into() } else { name }
}
