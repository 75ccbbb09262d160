//! The data plots: Fig. 4's distance curves, Fig. 6's knot table and Fig. 2's t-SNE scatter.

use std::path::Path;

use plotters::element::BitMapElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::canvas::{Area, DrawResult, bold, font, method_color, render_png};
use super::error::ReportError;
use super::records::TsnePoint;
use crate::results::{FeatureSample, KnotResult, MethodCurve, ShapeResult};

const PANEL: (u32, u32) = (400, 320);
const TITLE_H: u32 = 40;
/// Fig. 2's thumbnails are 32×32 `rgb8`, as `FeatureSample::thumbnail` documents.
const THUMB: u32 = 32;

/// One row of Fig. 4's panels: a shape per panel, optionally under a condition's name.
pub(crate) struct PanelRow<'a> {
    pub label: Option<&'a str>,
    pub shapes: &'a [ShapeResult],
}

/// Fig. 4: one panel per shape (side by side), one row per `rows` entry.
pub(crate) fn distance_curves(path: &Path, rows: &[PanelRow<'_>], methods: &[String]) -> Result<Vec<u8>, ReportError> {
    let cols = rows.iter().map(|r| r.shapes.len()).max().unwrap_or(0).max(1);
    let size = (PANEL.0 * cols as u32, TITLE_H + PANEL.1 * rows.len().max(1) as u32);
    render_png(path, size, |root| {
        let body = root.titled("TPS-RPM distance to the demonstration after each step", bold(22))?;
        let panels = body.split_evenly((rows.len().max(1), cols));
        for (r, row) in rows.iter().enumerate() {
            for (c, shape) in row.shapes.iter().enumerate() {
                let caption = match row.label {
                    Some(label) => format!("{label}: shape {}", shape.shape),
                    None => format!("shape {}", shape.shape),
                };
                curves_panel(&panels[r * cols + c], &caption, &shape.curves, methods)?;
            }
        }
        Ok(())
    })
}

/// A step's mean and std, if the mean is a number (a NaN distance is skipped, not plotted).
fn finite_steps(curve: &MethodCurve) -> Vec<(f64, f64, Option<f64>)> {
    curve
        .steps
        .iter()
        .filter(|s| s.mean_px.is_finite())
        .map(|s| (s.step as f64, s.mean_px, Some(s.std_px).filter(|v| v.is_finite())))
        .collect()
}

/// The axes' ranges: steps from 0 (the start) and distances covering every error bar.
fn curve_ranges(points: &[Vec<(f64, f64, Option<f64>)>]) -> (f64, f64, f64) {
    let all = points.iter().flatten();
    let max_step = all.clone().map(|p| p.0).fold(1.0, f64::max);
    let lo = all.clone().map(|&(_, m, s)| m - s.unwrap_or(0.0)).fold(0.0, f64::min);
    let hi = all.map(|&(_, m, s)| m + s.unwrap_or(0.0)).fold(0.0, f64::max);
    let hi = if hi > lo { hi + 0.1 * (hi - lo) } else { lo + 1.0 };
    (max_step + 0.5, lo, hi)
}

fn curves_panel(area: &Area<'_>, caption: &str, curves: &[MethodCurve], methods: &[String]) -> DrawResult<()> {
    let points: Vec<_> = curves.iter().map(finite_steps).collect();
    let (x_max, y_min, y_max) = curve_ranges(&points);
    let mut chart = ChartBuilder::on(area)
        .caption(caption, font(18))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(56)
        .build_cartesian_2d(0f64..x_max, y_min..y_max)?;
    chart
        .configure_mesh()
        .x_desc("step")
        .y_desc("TPS-RPM distance (px)")
        .x_labels((x_max as usize).clamp(2, 12))
        .x_label_formatter(&|x| format!("{x:.0}"))
        .label_style(font(13))
        .axis_desc_style(font(14))
        .draw()?;
    for (curve, pts) in curves.iter().zip(&points) {
        let color = method_color(methods, &curve.method);
        chart
            .draw_series(LineSeries::new(pts.iter().map(|p| (p.0, p.1)), color.stroke_width(2)))?
            .label(curve.method.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2)));
        let bars = pts.iter().filter_map(|&(x, m, s)| s.map(|s| (x, m, s)));
        chart.draw_series(bars.map(|(x, m, s)| ErrorBar::new_vertical(x, m - s, m, m + s, color.filled(), 8)))?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(font(13))
        .draw()?;
    Ok(())
}

const ROW_H: i32 = 30;
const KNOT_COLS: [i32; 3] = [16, 300, 470];

/// Fig. 6: successes / trials and the success rate per method, as a drawn table.
pub(crate) fn knot_table(path: &Path, knot: &[KnotResult]) -> Result<Vec<u8>, ReportError> {
    let height = (TITLE_H as i32 + ROW_H * (knot.len() as i32 + 1) + 16) as u32;
    render_png(path, (820, height), |root| {
        let body = root.titled("Knot-tying success (* ceiling)", bold(22))?;
        table_row(&body, 0, ["method", "successes / trials", "rate (95 % CI)"], true)?;
        for (i, k) in knot.iter().enumerate() {
            let counts = format!("{} / {}", k.successes, k.trials);
            let name = if k.ceiling {
                format!("{} *", k.method)
            } else {
                k.method.clone()
            };
            table_row(&body, i as i32 + 1, [&name, &counts, &success_rate(k)], false)?;
        }
        Ok(())
    })
}

/// `"38.0 % (25.9–51.8)"` with the 95 % Wilson interval, or "n/a" for a method with no trials.
pub(crate) fn success_rate(k: &KnotResult) -> String {
    if k.trials == 0 {
        "n/a".into()
    } else {
        let (lo, hi) = k.interval95();
        format!(
            "{:.1} % ({:.1}–{:.1})",
            100.0 * k.successes as f64 / k.trials as f64,
            100.0 * lo,
            100.0 * hi
        )
    }
}

fn table_row(area: &Area<'_>, row: i32, cells: [&str; 3], header: bool) -> DrawResult<()> {
    let (width, _) = area.dim_in_pixel();
    let mid = row * ROW_H + ROW_H / 2;
    let style = if header { bold(16) } else { font(16) }.pos(Pos::new(HPos::Left, VPos::Center));
    for (text, x) in cells.iter().zip(KNOT_COLS) {
        area.draw(&Text::new(text.to_string(), (x, mid), style.clone()))?;
    }
    let line = (row + 1) * ROW_H;
    let stroke = if header {
        BLACK.stroke_width(2)
    } else {
        RGBColor(200, 200, 200).stroke_width(1)
    };
    area.draw(&PathElement::new(vec![(8, line), (width as i32 - 8, line)], stroke))?;
    Ok(())
}

/// Fig. 2: the t-SNE embedding with each sample's thumbnail centred at its point.
pub(crate) fn tsne_thumbnails(
    path: &Path,
    points: &[TsnePoint],
    features: &[FeatureSample],
) -> Result<Vec<u8>, ReportError> {
    render_png(path, (720, 640), |root| {
        let body = root.titled("t-SNE of the model's image features", bold(22))?;
        let (xs, ys) = padded_ranges(points);
        let mut chart = ChartBuilder::on(&body)
            .margin(24)
            .x_label_area_size(36)
            .y_label_area_size(48)
            .build_cartesian_2d(xs, ys)?;
        chart
            .configure_mesh()
            .x_desc("t-SNE 1")
            .y_desc("t-SNE 2")
            .label_style(font(12))
            .draw()?;
        for (p, sample) in points.iter().zip(features) {
            let (px, py) = chart.backend_coord(&(p.x, p.y));
            draw_thumbnail(root, (px, py), &sample.thumbnail)?;
        }
        Ok(())
    })
}

/// The points' extent plus room for half a thumbnail at the edges.
fn padded_ranges(points: &[TsnePoint]) -> (std::ops::Range<f64>, std::ops::Range<f64>) {
    let range = |vals: Vec<f64>| {
        let lo = vals.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = vals.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if !lo.is_finite() || !hi.is_finite() {
            return -1.0..1.0;
        }
        let pad = ((hi - lo) * 0.1).max(1e-6);
        (lo - pad)..(hi + pad)
    };
    (
        range(points.iter().map(|p| p.x).collect()),
        range(points.iter().map(|p| p.y).collect()),
    )
}

/// A 32×32 thumbnail with a thin frame centred at `center`; a dot when the thumbnail is malformed.
fn draw_thumbnail(area: &Area<'_>, (cx, cy): (i32, i32), rgb: &[u8]) -> DrawResult<()> {
    let half = THUMB as i32 / 2;
    let corner = (cx - half, cy - half);
    match BitMapElement::<_>::with_owned_buffer(corner, (THUMB, THUMB), rgb.to_vec()) {
        Some(image) if rgb.len() == (THUMB * THUMB * 3) as usize => {
            area.draw(&image)?;
            let frame = [(corner.0 - 1, corner.1 - 1), (cx + half, cy + half)];
            area.draw(&Rectangle::new(frame, RGBColor(60, 60, 60).stroke_width(1)))?;
        }
        _ => area.draw(&Circle::new((cx, cy), 4, RGBColor(31, 119, 180).filled()))?,
    }
    Ok(())
}
