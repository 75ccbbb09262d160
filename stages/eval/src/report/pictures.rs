//! The image figures: Fig. 1's pick heat map and Fig. 5's execution strips, camera images with the
//! actions drawn on them.

use std::path::Path;

use plotters::element::BitMapElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use ropeline_schemas::action::PICK_GRID;
use ropeline_schemas::{ImageSize, PixelPoint};

use super::canvas::{Area, DrawResult, bold, font, render_png};
use super::error::ReportError;
use super::records::{HeatmapRecord, StripRecord};
use crate::results::{DrawnAction, ExecutionStrip, PickHeatmap};

const TITLE_H: u32 = 40;
const CAPTION_H: u32 = 26;
const ACTION_COLOR: RGBColor = RGBColor(255, 220, 0);

/// Where an image landed in a panel: its top-left corner and scale, to map image pixels there.
#[derive(Clone, Copy)]
struct Placement {
    x: f64,
    y: f64,
    scale: f64,
}

impl Placement {
    fn map(self, p: PixelPoint) -> (i32, i32) {
        (
            (self.x + p.x * self.scale).round() as i32,
            (self.y + p.y * self.scale).round() as i32,
        )
    }
}

/// A cell size that shows an image `width` wide, keeping its aspect ratio within sane bounds.
fn cell_size(size: ImageSize, width: u32) -> (u32, u32) {
    if size.width == 0 || size.height == 0 {
        return (width, width * 3 / 4);
    }
    let h = (f64::from(width) * f64::from(size.height) / f64::from(size.width)).round() as u32;
    (width, h.clamp(width / 4, width * 2))
}

/// Draws an `rgb8` image scaled (nearest neighbour) to fit `area`, centred; a grey box with a note
/// when the buffer does not match `size`, so one bad frame does not lose the whole figure.
fn draw_image(area: &Area<'_>, size: ImageSize, rgb: &[u8]) -> DrawResult<Option<Placement>> {
    let (aw, ah) = area.dim_in_pixel();
    let expected = size.width as usize * size.height as usize * 3;
    if expected == 0 || rgb.len() != expected || aw == 0 || ah == 0 {
        area.fill(&RGBColor(200, 200, 200))?;
        let style = font(13).pos(Pos::new(HPos::Center, VPos::Center));
        area.draw(&Text::new("no image", (aw as i32 / 2, ah as i32 / 2), style))?;
        return Ok(None);
    }
    let scale = (f64::from(aw) / f64::from(size.width)).min(f64::from(ah) / f64::from(size.height));
    let w = ((f64::from(size.width) * scale) as u32).clamp(1, aw);
    let h = ((f64::from(size.height) * scale) as u32).clamp(1, ah);
    let place = Placement {
        x: f64::from(aw - w) / 2.0,
        y: f64::from(ah - h) / 2.0,
        scale,
    };
    let pixels = resize_nearest(size, rgb, w, h);
    if let Some(image) = BitMapElement::<_>::with_owned_buffer((place.x as i32, place.y as i32), (w, h), pixels) {
        area.draw(&image)?;
    }
    Ok(Some(place))
}

fn resize_nearest(size: ImageSize, rgb: &[u8], w: u32, h: u32) -> Vec<u8> {
    let (sw, sh) = (size.width as usize, size.height as usize);
    let mut out = Vec::with_capacity(w as usize * h as usize * 3);
    for y in 0..h as usize {
        let sy = (y * sh / h as usize).min(sh - 1);
        for x in 0..w as usize {
            let sx = (x * sw / w as usize).min(sw - 1);
            let i = (sy * sw + sx) * 3;
            out.extend_from_slice(&rgb[i..i + 3]);
        }
    }
    out
}

/// A dot at the pick and an arrow from the pick to the drop.
fn draw_action(area: &Area<'_>, place: Placement, action: &DrawnAction, color: RGBColor) -> DrawResult<()> {
    let finite = |p: PixelPoint| p.x.is_finite() && p.y.is_finite();
    if !finite(action.pick) || !finite(action.drop) {
        return Ok(());
    }
    let (from, to) = (place.map(action.pick), place.map(action.drop));
    let style = color.stroke_width(2);
    area.draw(&PathElement::new(vec![from, to], style))?;
    let (dx, dy) = (f64::from(to.0 - from.0), f64::from(to.1 - from.1));
    let len = dx.hypot(dy);
    if len >= 1.0 {
        // Two barbs at ±25° behind the tip, their length fixed so short moves still read as arrows.
        let (ux, uy, barb) = (dx / len, dy / len, 9.0_f64.min(len * 0.6));
        for angle in [0.44_f64, -0.44] {
            let (c, s) = (angle.cos(), angle.sin());
            let bx = to.0 as f64 - barb * (ux * c - uy * s);
            let by = to.1 as f64 - barb * (ux * s + uy * c);
            area.draw(&PathElement::new(
                vec![to, (bx.round() as i32, by.round() as i32)],
                style,
            ))?;
        }
    }
    area.draw(&Circle::new(from, 4, color.filled()))?;
    area.draw(&Circle::new(from, 4, BLACK.stroke_width(1)))?;
    Ok(())
}

/// Splits off a caption strip above `area` and writes `text` centred in it.
fn captioned<'a>(area: &Area<'a>, text: &str) -> DrawResult<Area<'a>> {
    let (top, rest) = area.split_vertically(CAPTION_H);
    let (w, _) = top.dim_in_pixel();
    let style = font(15).pos(Pos::new(HPos::Center, VPos::Center));
    top.draw(&Text::new(
        text.to_string(),
        (w as i32 / 2, CAPTION_H as i32 / 2),
        style,
    ))?;
    Ok(rest)
}

/// Fig. 1: the current image under the pick probabilities, the goal image beside it.
pub(crate) fn pick_heatmap(path: &Path, record: &HeatmapRecord, heatmap: &PickHeatmap) -> Result<Vec<u8>, ReportError> {
    let (cw, ch) = cell_size(heatmap.image_size, 320);
    let size = (2 * cw + 30, TITLE_H + CAPTION_H + ch + 10);
    render_png(path, size, |root| {
        let body = root.titled(&record.title, bold(20))?.margin(0, 10, 10, 10);
        let panels = body.split_evenly((1, 2));
        let current = captioned(&panels[0].margin(0, 0, 0, 5), "current image and pick probabilities")?;
        if let Some(place) = draw_image(&current, heatmap.image_size, &heatmap.image)? {
            draw_probabilities(&current, place, heatmap.image_size, &record.pick_probs)?;
            draw_action(&current, place, &record.chosen, ACTION_COLOR)?;
        }
        let goal = captioned(&panels[1].margin(0, 0, 5, 0), "goal image")?;
        draw_image(&goal, heatmap.image_size, &heatmap.goal)?;
        Ok(())
    })
}

/// The `PICK_GRID²` probabilities as translucent cells, scaled to the largest so the mode is
/// always visible; skipped when the grid has the wrong size or no mass.
fn draw_probabilities(area: &Area<'_>, place: Placement, size: ImageSize, probs: &[f32]) -> DrawResult<()> {
    let grid = PICK_GRID as usize;
    let clean = |p: f32| if p.is_finite() && p > 0.0 { f64::from(p) } else { 0.0 };
    let max = probs.iter().map(|&p| clean(p)).fold(0.0, f64::max);
    if probs.len() != grid * grid || max <= 0.0 {
        return Ok(());
    }
    let (cw, ch) = (
        f64::from(size.width) / grid as f64,
        f64::from(size.height) / grid as f64,
    );
    for (i, &p) in probs.iter().enumerate() {
        let v = clean(p) / max;
        if v < 0.02 {
            continue;
        }
        let (row, col) = ((i / grid) as f64, (i % grid) as f64);
        let a = place.map(PixelPoint::new(col * cw, row * ch));
        let b = place.map(PixelPoint::new((col + 1.0) * cw, (row + 1.0) * ch));
        area.draw(&Rectangle::new([a, b], heat_color(v).mix(0.2 + 0.5 * v).filled()))?;
    }
    Ok(())
}

/// A blue → yellow → red ramp for `v` in [0, 1].
fn heat_color(v: f64) -> RGBColor {
    let lerp = |a: f64, b: f64, t: f64| (a + (b - a) * t).round() as u8;
    if v < 0.5 {
        let t = v * 2.0;
        RGBColor(lerp(40.0, 255.0, t), lerp(60.0, 230.0, t), lerp(255.0, 0.0, t))
    } else {
        let t = (v - 0.5) * 2.0;
        RGBColor(255, lerp(230.0, 0.0, t), 0)
    }
}

const LABEL_W: u32 = 150;
const STRIP_CELL_W: u32 = 160;

/// Fig. 5: the demonstration's images in the top row, the robot's below with each action drawn on
/// the image it was taken from.
pub(crate) fn execution_strip(
    path: &Path,
    record: &StripRecord,
    strip: &ExecutionStrip,
) -> Result<Vec<u8>, ReportError> {
    let cols = strip.demo_images.len().max(strip.robot_images.len()).max(1);
    let (cw, ch) = cell_size(strip.image_size, STRIP_CELL_W);
    let size = (
        LABEL_W + cols as u32 * (cw + 6) + 10,
        TITLE_H + CAPTION_H + 2 * (ch + 6) + 10,
    );
    let title = format!(
        "Shape {}: demonstration and execution by {}",
        record.shape, record.method
    );
    render_png(path, size, |root| {
        let body = root.titled(&title, bold(20))?.margin(0, 10, 0, 10);
        let (labels, grid) = body.split_horizontally(LABEL_W);
        let (header, grid) = grid.split_vertically(CAPTION_H);
        let (_, labels) = labels.split_vertically(CAPTION_H);
        step_headers(&header, cols)?;
        row_labels(&labels, ["demonstration", &record.method])?;
        let cells = grid.split_evenly((2, cols));
        for (t, image) in strip.demo_images.iter().enumerate() {
            draw_image(&cells[t].margin(3, 3, 3, 3), strip.image_size, image)?;
        }
        for (t, image) in strip.robot_images.iter().enumerate() {
            let cell = cells[cols + t].margin(3, 3, 3, 3);
            let placed = draw_image(&cell, strip.image_size, image)?;
            if let (Some(place), Some(action)) = (placed, record.actions.get(t)) {
                draw_action(&cell, place, action, ACTION_COLOR)?;
            }
        }
        Ok(())
    })
}

fn step_headers(header: &Area<'_>, cols: usize) -> DrawResult<()> {
    for (t, cell) in header.split_evenly((1, cols)).iter().enumerate() {
        let (w, h) = cell.dim_in_pixel();
        let style = font(13).pos(Pos::new(HPos::Center, VPos::Center));
        cell.draw(&Text::new(format!("t = {t}"), (w as i32 / 2, h as i32 / 2), style))?;
    }
    Ok(())
}

fn row_labels(labels: &Area<'_>, names: [&str; 2]) -> DrawResult<()> {
    for (cell, name) in labels.split_evenly((2, 1)).iter().zip(names) {
        let (_, h) = cell.dim_in_pixel();
        let style = bold(15).pos(Pos::new(HPos::Left, VPos::Center));
        cell.draw(&Text::new(name.to_string(), (4, h as i32 / 2), style))?;
    }
    Ok(())
}
