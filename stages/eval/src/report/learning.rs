//! The learning curve of `ropeline reproduce`: validation pick accuracy and final imitation
//! distance against the number of interactions a model was trained on, random models as lines,
//! the random + active model as its own marker.

use std::path::Path;

use plotters::prelude::*;

use super::canvas::{Area, DrawResult, bold, font, register_font, render_png};
use super::error::ReportError;

/// One trained model on the curve.
#[derive(Debug, Clone, PartialEq)]
pub struct LearningPoint {
    pub label: String,
    /// Interactions it was trained on (random plus active).
    pub interactions: u64,
    /// Trained with active data (drawn as a marker, not on the random line).
    pub active: bool,
    /// Validation pick accuracy within one cell, 0–1.
    pub pick_within_one: Option<f64>,
    /// Per shape: (shape, mean final distance px, std).
    pub final_px: Vec<(String, f64, f64)>,
}

const PANEL: (u32, u32) = (520, 380);
const COLOURS: [RGBColor; 4] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
];

/// Draws the two panels into `path`.
pub fn learning_curve_figure(path: &Path, points: &[LearningPoint]) -> Result<(), ReportError> {
    if !register_font() {
        return Err(ReportError::Draw {
            path: path.to_path_buf(),
            message: "the embedded font could not be registered".into(),
        });
    }
    let png = render_png(path, (PANEL.0 * 2, PANEL.1 + 40), |root| {
        let body = root.titled(
            "Learning curve: random models (lines), random + active (squares)",
            bold(20),
        )?;
        let panels = body.split_evenly((1, 2));
        let accuracy: Vec<Series> = vec![(
            "val pick within one cell (%)".into(),
            points
                .iter()
                .filter_map(|p| {
                    p.pick_within_one
                        .map(|a| (p.interactions as f64, 100.0 * a, 0.0, p.active))
                })
                .collect(),
        )];
        panel(&panels[0], "validation accuracy", "pick within one cell (%)", &accuracy)?;
        let mut shapes: Vec<String> = Vec::new();
        for p in points {
            for (s, _, _) in &p.final_px {
                if !shapes.contains(s) {
                    shapes.push(s.clone());
                }
            }
        }
        let distances: Vec<Series> = shapes
            .iter()
            .map(|s| {
                let series = points
                    .iter()
                    .filter_map(|p| {
                        let (_, m, sd) = p.final_px.iter().find(|(n, _, _)| n == s)?;
                        m.is_finite().then_some((
                            p.interactions as f64,
                            *m,
                            if sd.is_finite() { *sd } else { 0.0 },
                            p.active,
                        ))
                    })
                    .collect();
                (format!("shape {s}"), series)
            })
            .collect();
        panel(
            &panels[1],
            "final distance with imitation",
            "TPS-RPM distance (px)",
            &distances,
        )
    })?;
    std::fs::write(path, png).map_err(|source| ReportError::Write {
        path: path.to_path_buf(),
        source,
    })
}

/// A named series of (interactions, value, spread, trained with active data).
type Series = (String, Vec<(f64, f64, f64, bool)>);

fn panel(area: &Area<'_>, caption: &str, y_desc: &str, series: &[Series]) -> DrawResult<()> {
    let all = series.iter().flat_map(|s| s.1.iter());
    let x_min = all.clone().map(|p| p.0).fold(f64::INFINITY, f64::min).max(1.0);
    let x_max = all.clone().map(|p| p.0).fold(1.0, f64::max).max(x_min * 2.0);
    let y_max = all.map(|p| p.1 + p.2).fold(1.0, f64::max) * 1.1;
    let mut chart = ChartBuilder::on(area)
        .caption(caption, font(17))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(56)
        .build_cartesian_2d((x_min / 1.5..x_max * 1.5).log_scale(), 0f64..y_max)?;
    chart
        .configure_mesh()
        .x_desc("interactions trained on")
        .x_labels(6)
        .light_line_style(RGBColor(238, 238, 238))
        .y_desc(y_desc)
        .x_label_formatter(&|x| format!("{x:.0}"))
        .label_style(font(13))
        .draw()?;
    for (i, (name, pts)) in series.iter().enumerate() {
        let colour = COLOURS[i % COLOURS.len()];
        let random: Vec<_> = pts.iter().filter(|p| !p.3).collect();
        chart
            .draw_series(LineSeries::new(
                random.iter().map(|p| (p.0, p.1)),
                colour.stroke_width(2),
            ))?
            .label(name.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2)));
        chart.draw_series(
            pts.iter()
                .map(|p| ErrorBar::new_vertical(p.0, p.1 - p.2, p.1, p.1 + p.2, colour.filled(), 6)),
        )?;
        chart.draw_series(random.iter().map(|p| Circle::new((p.0, p.1), 4, colour.filled())))?;
        chart.draw_series(pts.iter().filter(|p| p.3).map(|p| {
            Rectangle::new(
                [(p.0 / 1.06, p.1 - y_max * 0.015), (p.0 * 1.06, p.1 + y_max * 0.015)],
                colour.filled(),
            )
        }))?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(font(13))
        .draw()?;
    Ok(())
}
