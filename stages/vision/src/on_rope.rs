//! Decoding a discretised action onto the rope: the model's pick classes are grid cells many times
//! wider than the rope, so a pick decoded at the cell's centre usually misses it. On-rope decoding
//! restricts the pick to cells that hold rope pixels (a masked argmax over the model's pick
//! scores) and puts the pick on the rope pixel of the chosen cell nearest its centre. The plain
//! decoding ([`PickDecoding::CellCentre`], `--decode argmax`) is kept to measure what it costs.
//!
//! Only the current image's segmentation is used, never a simulator's true state, so the same
//! decoding runs on a real robot's camera. This module does not choose directions or lengths:
//! those stay at their bins' centres, or where a model's [`BinOffsets`] put them inside the bins
//! (which also move the point the pick is snapped nearest to).

use std::fmt;
use std::str::FromStr;

use ropeline_schemas::action::PICK_CLASSES;
use ropeline_schemas::{Action, ActionGrid, BinOffsets, DiscreteAction, PickClass, PixelPoint};
use serde::{Deserialize, Serialize};

use crate::segment::RopeMask;

/// How a pick class becomes a pick point.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PickDecoding {
    /// Masked argmax over the cells holding rope, the pick on the rope pixel nearest the cell's
    /// centre.
    #[default]
    OnRope,
    /// Plain argmax, the pick at the cell's centre (then snapped onto the rope by the loop).
    CellCentre,
}

impl PickDecoding {
    pub fn name(self) -> &'static str {
        match self {
            Self::OnRope => "on_rope",
            Self::CellCentre => "argmax",
        }
    }
}

impl fmt::Display for PickDecoding {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for PickDecoding {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim() {
            "on_rope" | "on-rope" => Ok(Self::OnRope),
            "argmax" | "cell_centre" => Ok(Self::CellCentre),
            other => Err(format!("unknown pick decoding {other:?}; use on_rope or argmax")),
        }
    }
}

/// Per pick class (row-major over the grid), whether the cell holds at least one rope pixel of
/// `mask` (a pixel belongs to the cell its centre falls in). The grid and the mask must be of the
/// same image; pixels outside the grid's image are ignored.
pub fn rope_cells(mask: &RopeMask, grid: &ActionGrid) -> Vec<bool> {
    let mut cells = vec![false; PICK_CLASSES as usize];
    for (x, y) in mask.pixels() {
        if let Ok(class) = grid.pick_class(pixel_centre(x, y)) {
            cells[class.index() as usize] = true;
        }
    }
    cells
}

/// The centre of the rope pixel of `cell` nearest the cell's centre, or `None` when the cell holds
/// no rope (ties go to the first pixel in row-major order).
pub fn rope_pixel_in_cell(mask: &RopeMask, grid: &ActionGrid, cell: PickClass) -> Option<PixelPoint> {
    rope_pixel_in_cell_nearest(mask, grid, cell, grid.pick_cell_centre(cell))
}

/// The centre of the rope pixel of `cell` nearest `target`, or `None` when the cell holds no rope
/// (ties go to the first pixel in row-major order).
pub fn rope_pixel_in_cell_nearest(
    mask: &RopeMask,
    grid: &ActionGrid,
    cell: PickClass,
    target: PixelPoint,
) -> Option<PixelPoint> {
    let mut best: Option<(f64, PixelPoint)> = None;
    for (x, y) in mask.pixels() {
        let p = pixel_centre(x, y);
        if grid.pick_class(p) != Ok(cell) {
            continue;
        }
        let d2 = (p.x - target.x).powi(2) + (p.y - target.y).powi(2);
        if best.is_none_or(|(b, _)| d2 < b) {
            best = Some((d2, p));
        }
    }
    best.map(|(_, p)| p)
}

/// The class of the highest score among allowed cells; among all cells when none is allowed (an
/// image without rope), so there is always an answer. Ties go to the lowest class.
pub fn masked_argmax(scores: &[f32], allowed: &[bool]) -> usize {
    let is_allowed = |i: usize| allowed.get(i).copied().unwrap_or(false);
    let any_allowed = (0..scores.len()).any(is_allowed);
    let mut best: Option<(usize, f32)> = None;
    for (i, &s) in scores.iter().enumerate() {
        if any_allowed && !is_allowed(i) {
            continue;
        }
        let s = if s.is_nan() { f32::NEG_INFINITY } else { s };
        if best.is_none_or(|(_, b)| s > b) {
            best = Some((i, s));
        }
    }
    best.map_or(0, |(i, _)| i)
}

/// Decodes `d` with `decoding`: θ and length at their bins' centres; the pick at the cell's centre
/// or, on the rope, at [`rope_pixel_in_cell`] (the cell's centre when the cell holds no rope).
pub fn decode(grid: &ActionGrid, d: &DiscreteAction, mask: &RopeMask, decoding: PickDecoding) -> Action {
    decode_with_offsets(grid, d, &BinOffsets::default(), mask, decoding)
}

/// [`decode`] of the action at `offsets` inside the bins of `d`: θ and length there; the pick
/// there or, on the rope, at the cell's rope pixel nearest it (where the offsets put the pick when
/// the cell holds no rope).
pub fn decode_with_offsets(
    grid: &ActionGrid,
    d: &DiscreteAction,
    offsets: &BinOffsets,
    mask: &RopeMask,
    decoding: PickDecoding,
) -> Action {
    let plain = grid.decode_with_offsets(d, offsets);
    if decoding == PickDecoding::CellCentre {
        return plain;
    }
    match rope_pixel_in_cell_nearest(mask, grid, d.pick, plain.pick()) {
        // A rope pixel's centre is inside the image and θ, length came from a valid action.
        Some(p) => Action::new(grid.image(), p, plain.theta(), plain.length_m()).unwrap_or(plain),
        None => plain,
    }
}

fn pixel_centre(x: u32, y: u32) -> PixelPoint {
    PixelPoint::new(f64::from(x) + 0.5, f64::from(y) + 0.5)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::segment::{RopeColour, SegmentConfig, TableColour, segment};
    use ropeline_schemas::{ImageSize, LengthBin, ThetaBin};

    /// A 240×240 red-rope mask of a horizontal rope 3 px thick at rows `y0..y0+3`, x in 30..200.
    fn rope_mask(y0: u32) -> RopeMask {
        let size = ImageSize::new(240, 240);
        let mut rgb = vec![0u8; 240 * 240 * 3];
        for y in 0..240u32 {
            for x in 0..240u32 {
                let i = ((y * 240 + x) * 3) as usize;
                let rope = (y0..y0 + 3).contains(&y) && (30..200).contains(&x);
                let c = if rope { [200, 30, 25] } else { [52, 128, 70] };
                rgb[i..i + 3].copy_from_slice(&c);
            }
        }
        segment(
            &rgb,
            size,
            &SegmentConfig::for_presets(RopeColour::Red, TableColour::Green),
        )
        .unwrap()
    }

    #[test]
    fn cells_with_rope_are_the_ones_the_rope_crosses() {
        let grid = ActionGrid::new(ImageSize::new(240, 240));
        // Rows 100..103 lie in grid row 8 (12-px cells); x 30..200 spans columns 2..=16.
        let cells = rope_cells(&rope_mask(100), &grid);
        let on: Vec<(u32, u32)> = (0..PICK_CLASSES)
            .filter(|&i| cells[i as usize])
            .map(|i| (i / 20, i % 20))
            .collect();
        assert_eq!(on, (2..=16).map(|c| (8, c)).collect::<Vec<_>>());
    }

    #[test]
    fn on_rope_decoding_lands_on_the_rope_and_argmax_at_the_centre() {
        let grid = ActionGrid::new(ImageSize::new(240, 240));
        let mask = rope_mask(100);
        let d = DiscreteAction {
            pick: PickClass::from_cell(8, 5).unwrap(),
            theta: ThetaBin::new(0).unwrap(),
            length: LengthBin::new(3).unwrap(),
        };
        let centre = decode(&grid, &d, &mask, PickDecoding::CellCentre);
        assert_eq!(centre.pick(), PixelPoint::new(66.0, 102.0));
        let on = decode(&grid, &d, &mask, PickDecoding::OnRope);
        // The cell centre is at y = 102; rope rows are 100..=102, the nearest pixel centre 101.5.
        assert_eq!(on.pick(), PixelPoint::new(65.5, 101.5));
        assert_eq!((on.theta(), on.length_m()), (centre.theta(), centre.length_m()));
        // A cell without rope keeps its centre.
        let off = DiscreteAction {
            pick: PickClass::from_cell(3, 5).unwrap(),
            ..d
        };
        assert_eq!(decode(&grid, &off, &mask, PickDecoding::OnRope), grid.decode(&off));
    }

    #[test]
    fn offsets_move_the_pick_along_the_rope_and_set_theta_and_length() {
        let grid = ActionGrid::new(ImageSize::new(240, 240));
        let mask = rope_mask(100);
        let d = DiscreteAction {
            pick: PickClass::from_cell(8, 5).unwrap(),
            theta: ThetaBin::new(0).unwrap(),
            length: LengthBin::new(3).unwrap(),
        };
        // Cell (8, 5) spans x 60..72, y 96..108: the offsets put the pick at (70.8, 100.8), whose
        // nearest rope pixel (rows 100..=102) is centred at (70.5, 100.5).
        let offsets = BinOffsets {
            pick_dx: 0.4,
            pick_dy: -0.1,
            theta: 0.25,
            length: -0.5,
        };
        let on = decode_with_offsets(&grid, &d, &offsets, &mask, PickDecoding::OnRope);
        assert_eq!(on.pick(), PixelPoint::new(70.5, 100.5));
        let plain = grid.decode_with_offsets(&d, &offsets);
        assert_eq!((on.theta(), on.length_m()), (plain.theta(), plain.length_m()));
        assert_ne!(on.theta(), grid.decode(&d).theta());
        let centre = decode_with_offsets(&grid, &d, &offsets, &mask, PickDecoding::CellCentre);
        assert_eq!(centre, plain);
        // Zero offsets are the plain on-rope decoding.
        assert_eq!(
            decode_with_offsets(&grid, &d, &BinOffsets::default(), &mask, PickDecoding::OnRope),
            decode(&grid, &d, &mask, PickDecoding::OnRope)
        );
    }

    #[test]
    fn masked_argmax_keeps_to_allowed_cells() {
        let scores = [0.9, 0.1, 0.5, 0.7];
        assert_eq!(masked_argmax(&scores, &[false, true, true, false]), 2);
        assert_eq!(masked_argmax(&scores, &[false; 4]), 0, "no rope: plain argmax");
        assert_eq!(masked_argmax(&[f32::NEG_INFINITY; 3], &[false, true, false]), 1);
        assert_eq!("argmax".parse::<PickDecoding>(), Ok(PickDecoding::CellCentre));
        assert!("nearest".parse::<PickDecoding>().is_err());
    }
}
