//! The paper's action space and its discretisation.
//!
//! An action picks the rope at a pixel of the camera image, lifts it, and drops it at the point
//! reached by moving `length` metres on the table in direction `theta` (radians, counter-clockwise
//! from the table's +x axis, see [`TablePoint`](crate::geometry::TablePoint)). The inverse model
//! predicts it as three classifications: the pick on a 20×20 grid (400 classes) over the image or
//! over a [`PickRegion`] of it, θ in 36 uniform bins over [0, 2π), and the length in 10 uniform
//! bins over [0.01, 0.15] m.
//!
//! Continuous and discretised actions are different types, so that a bin index is never mistaken
//! for a pixel or an angle. Out-of-range values are errors, never clamped.
//!
//! A discretised action loses where inside its bins the action lay, and that costs: decoded at the
//! bins' centres, the demonstrations' own knot actions tie 8 knots of 50 against 47 of 50 as given
//! (docs/evaluation.md). [`BinOffsets`] keep it: the pick's offset from its cell's centre and θ's
//! and the length's offsets from their bins' centres, each in units of its bin, so that a model can
//! regress them beside the three classifications ([`ActionGrid::decode_with_offsets`]).

use std::f64::consts::TAU;

use serde::{Deserialize, Serialize};

use crate::geometry::{ImageSize, PixelPoint};

/// Version of the action space and its discretisation.
pub const ACTION_SPACE_VERSION: u32 = 1;

/// Pick grid: cells per side of the pick region (the whole image unless a [`PickRegion`] says).
pub const PICK_GRID: u32 = 20;
/// Number of pick classes (`PICK_GRID²`).
pub const PICK_CLASSES: u32 = PICK_GRID * PICK_GRID;
/// Number of direction bins over [0, 2π).
pub const THETA_BINS: u32 = 36;
/// Number of length bins over [`MIN_LENGTH_M`, `MAX_LENGTH_M`].
pub const LENGTH_BINS: u32 = 10;
/// Shortest drag, metres (1 cm).
pub const MIN_LENGTH_M: f64 = 0.01;
/// Longest drag, metres (15 cm).
pub const MAX_LENGTH_M: f64 = 0.15;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ActionError {
    #[error("pick point ({x}, {y}) px is not a finite point inside the {image} image")]
    PickOutsideImage { x: f64, y: f64, image: ImageSize },
    #[error("direction θ = {0} rad is outside [0, 2π)")]
    ThetaOutOfRange(f64),
    #[error("length {0} m is outside [0.01, 0.15] m (1 to 15 cm)")]
    LengthOutOfRange(f64),
    #[error("pick class {0} is outside 0..400")]
    PickClassOutOfRange(u32),
    #[error("direction bin {0} is outside 0..36")]
    ThetaBinOutOfRange(u32),
    #[error("length bin {0} is outside 0..10")]
    LengthBinOutOfRange(u32),
    #[error(
        "pick region {0:?} is not [x0, y0, x1, y1] with 0 <= x0 < x1 <= 1 and 0 <= y0 < y1 <= 1 (fractions of the image)"
    )]
    BadPickRegion([f64; 4]),
}

/// A continuous pick-and-place action, validated on construction.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Action {
    pick: PixelPoint,
    theta: f64,
    length_m: f64,
}

impl Action {
    /// Validates every component against the image it refers to.
    pub fn new(image: ImageSize, pick: PixelPoint, theta: f64, length_m: f64) -> Result<Self, ActionError> {
        if !(pick.is_finite() && image.contains(pick)) {
            return Err(ActionError::PickOutsideImage {
                x: pick.x,
                y: pick.y,
                image,
            });
        }
        if !(theta.is_finite() && (0.0..TAU).contains(&theta)) {
            return Err(ActionError::ThetaOutOfRange(theta));
        }
        if !(length_m.is_finite() && (MIN_LENGTH_M..=MAX_LENGTH_M).contains(&length_m)) {
            return Err(ActionError::LengthOutOfRange(length_m));
        }
        Ok(Self { pick, theta, length_m })
    }

    /// Wraps any finite angle into [0, 2π), for callers that compute directions with `atan2`.
    pub fn wrap_theta(theta: f64) -> f64 {
        let t = theta.rem_euclid(TAU);
        // rem_euclid can return TAU itself for tiny negative inputs.
        if t >= TAU { 0.0 } else { t }
    }

    pub fn pick(&self) -> PixelPoint {
        self.pick
    }

    /// Direction of the drag, radians in [0, 2π), counter-clockwise from the table's +x axis.
    pub fn theta(&self) -> f64 {
        self.theta
    }

    /// Length of the drag on the table, metres in [0.01, 0.15].
    pub fn length_m(&self) -> f64 {
        self.length_m
    }
}

/// A pick cell of the 20×20 grid: `row * 20 + col`, row 0 at the image's top.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct PickClass(u16);

/// A direction bin: bin `k` covers [k, k + 1) · 2π/36.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct ThetaBin(u8);

/// A length bin: bin `k` covers [0.01 + k·0.014, 0.01 + (k + 1)·0.014) m; the last bin is closed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct LengthBin(u8);

macro_rules! bin_type {
    ($name:ident, $repr:ty, $count:expr, $err:ident) => {
        impl $name {
            pub const COUNT: u32 = $count;

            pub fn new(index: u32) -> Result<Self, ActionError> {
                if index < $count {
                    Ok(Self(index as $repr))
                } else {
                    Err(ActionError::$err(index))
                }
            }

            pub fn index(self) -> u32 {
                u32::from(self.0)
            }

            pub fn all() -> impl Iterator<Item = Self> {
                (0..$count).map(|i| Self(i as $repr))
            }
        }
    };
}

bin_type!(PickClass, u16, PICK_CLASSES, PickClassOutOfRange);
bin_type!(ThetaBin, u8, THETA_BINS, ThetaBinOutOfRange);
bin_type!(LengthBin, u8, LENGTH_BINS, LengthBinOutOfRange);

impl PickClass {
    pub fn from_cell(row: u32, col: u32) -> Result<Self, ActionError> {
        if row >= PICK_GRID || col >= PICK_GRID {
            return Err(ActionError::PickClassOutOfRange(
                row.saturating_mul(PICK_GRID).saturating_add(col),
            ));
        }
        Self::new(row * PICK_GRID + col)
    }

    pub fn row(self) -> u32 {
        self.index() / PICK_GRID
    }

    pub fn col(self) -> u32 {
        self.index() % PICK_GRID
    }

    /// Chebyshev distance between two cells, for "within one cell" accuracy.
    pub fn cell_distance(self, other: Self) -> u32 {
        self.row().abs_diff(other.row()).max(self.col().abs_diff(other.col()))
    }
}

impl ThetaBin {
    /// Circular distance in bins (bin 0 and bin 35 are neighbours).
    pub fn circular_distance(self, other: Self) -> u32 {
        let d = self.index().abs_diff(other.index());
        d.min(THETA_BINS - d)
    }
}

impl LengthBin {
    pub fn distance(self, other: Self) -> u32 {
        self.index().abs_diff(other.index())
    }
}

/// An action as the inverse model's three class labels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct DiscreteAction {
    pub pick: PickClass,
    pub theta: ThetaBin,
    pub length: LengthBin,
}

/// Where a continuous action lies inside its bins, each component in units of its own bin and in
/// [-0.5, 0.5]: 0 is the bin's centre. `pick_dx`/`pick_dy` in cell widths/heights (x right, y
/// down), `theta` in direction bins, `length` in length bins.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct BinOffsets {
    pub pick_dx: f32,
    pub pick_dy: f32,
    pub theta: f32,
    pub length: f32,
}

impl BinOffsets {
    /// The four components, in the order above.
    pub fn to_array(self) -> [f32; 4] {
        [self.pick_dx, self.pick_dy, self.theta, self.length]
    }

    /// From the four components in [`Self::to_array`]'s order, each clamped into [-0.5, 0.5] (a
    /// regression's output may overshoot its bin; NaN becomes the bin's centre).
    pub fn clamped(values: [f32; 4]) -> Self {
        let c = |v: f32| if v.is_nan() { 0.0 } else { v.clamp(-0.5, 0.5) };
        Self {
            pick_dx: c(values[0]),
            pick_dy: c(values[1]),
            theta: c(values[2]),
            length: c(values[3]),
        }
    }
}

/// The part of the image the pick grid covers, in fractions of the image's width and height (so
/// one region serves every image size): `x0 ≤ x < x1`, `y0 ≤ y < y1`, within [0, 1]. The paper's
/// grid covers the whole image; a region over the workspace the rope can reach gives smaller cells
/// for the same 400 classes. Picks outside the region belong to its nearest edge cell.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "[f64; 4]", into = "[f64; 4]")]
pub struct PickRegion {
    x0: f64,
    y0: f64,
    x1: f64,
    y1: f64,
}

impl PickRegion {
    /// The paper's grid: the whole image.
    pub const WHOLE_IMAGE: PickRegion = PickRegion {
        x0: 0.0,
        y0: 0.0,
        x1: 1.0,
        y1: 1.0,
    };

    /// The region `[x0, x1) × [y0, y1)`, fractions of the image; errors unless
    /// `0 ≤ x0 < x1 ≤ 1` and `0 ≤ y0 < y1 ≤ 1`.
    pub fn new(x0: f64, y0: f64, x1: f64, y1: f64) -> Result<Self, ActionError> {
        let ordered = |a: f64, b: f64| a.is_finite() && b.is_finite() && 0.0 <= a && a < b && b <= 1.0;
        if !(ordered(x0, x1) && ordered(y0, y1)) {
            return Err(ActionError::BadPickRegion([x0, y0, x1, y1]));
        }
        Ok(Self { x0, y0, x1, y1 })
    }

    /// `[x0, y0, x1, y1]`.
    pub fn to_array(self) -> [f64; 4] {
        [self.x0, self.y0, self.x1, self.y1]
    }

    pub fn is_whole_image(&self) -> bool {
        *self == Self::WHOLE_IMAGE
    }

    /// The region in pixels of `image`: `(left, top, width, height)`.
    fn in_pixels(&self, image: ImageSize) -> (f64, f64, f64, f64) {
        let (w, h) = (f64::from(image.width), f64::from(image.height));
        (
            self.x0 * w,
            self.y0 * h,
            (self.x1 - self.x0) * w,
            (self.y1 - self.y0) * h,
        )
    }
}

impl Default for PickRegion {
    fn default() -> Self {
        Self::WHOLE_IMAGE
    }
}

impl TryFrom<[f64; 4]> for PickRegion {
    type Error = ActionError;

    fn try_from(v: [f64; 4]) -> Result<Self, Self::Error> {
        Self::new(v[0], v[1], v[2], v[3])
    }
}

impl From<PickRegion> for [f64; 4] {
    fn from(r: PickRegion) -> Self {
        r.to_array()
    }
}

/// The discretisation of actions for one camera image size: the pick grid over a [`PickRegion`]
/// of the image (the whole image unless [`Self::with_region`] says otherwise), θ and the length in
/// uniform bins.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ActionGrid {
    image: ImageSize,
    #[serde(default)]
    region: PickRegion,
}

const THETA_BIN_WIDTH: f64 = TAU / THETA_BINS as f64;
const LENGTH_BIN_WIDTH: f64 = (MAX_LENGTH_M - MIN_LENGTH_M) / LENGTH_BINS as f64;

impl ActionGrid {
    /// The paper's discretisation: the pick grid over the whole image.
    pub fn new(image: ImageSize) -> Self {
        Self {
            image,
            region: PickRegion::WHOLE_IMAGE,
        }
    }

    /// The same discretisation with the pick grid over `region`.
    pub fn with_region(self, region: PickRegion) -> Self {
        Self { region, ..self }
    }

    pub fn region(&self) -> PickRegion {
        self.region
    }

    pub fn image(&self) -> ImageSize {
        self.image
    }

    pub fn encode(&self, action: &Action) -> Result<DiscreteAction, ActionError> {
        Ok(DiscreteAction {
            pick: self.pick_class(action.pick())?,
            theta: theta_bin(action.theta())?,
            length: length_bin(action.length_m())?,
        })
    }

    /// The action at the centre of every bin.
    pub fn decode(&self, d: &DiscreteAction) -> Action {
        let pick = self.pick_cell_centre(d.pick);
        let theta = (f64::from(d.theta.index()) + 0.5) * THETA_BIN_WIDTH;
        let length = MIN_LENGTH_M + (f64::from(d.length.index()) + 0.5) * LENGTH_BIN_WIDTH;
        Action {
            pick,
            theta,
            length_m: length,
        }
    }

    /// Where `action` lies inside the bins of `d` (its own encoding, or bins a model chose), each
    /// offset clamped into [-0.5, 0.5] so that the bins of `d` stay the bins decoded.
    pub fn offsets(&self, action: &Action, d: &DiscreteAction) -> BinOffsets {
        let centre = self.decode(d);
        let (cw, ch) = self.cell_size();
        // θ's offset is circular: an action at 359° is half a bin from bin 35's centre, not 35.
        let dtheta = (action.theta() - centre.theta() + TAU / 2.0).rem_euclid(TAU) - TAU / 2.0;
        BinOffsets::clamped([
            ((action.pick().x - centre.pick().x) / cw) as f32,
            ((action.pick().y - centre.pick().y) / ch) as f32,
            (dtheta / THETA_BIN_WIDTH) as f32,
            ((action.length_m() - centre.length_m()) / LENGTH_BIN_WIDTH) as f32,
        ])
    }

    /// The action at `offsets` inside the bins of `d`; with zero offsets, [`Self::decode`]. The
    /// pick stays inside the image (a cell's far edge maps to just inside it), θ wraps into
    /// [0, 2π), and the length stays within [0.01, 0.15] m.
    pub fn decode_with_offsets(&self, d: &DiscreteAction, offsets: &BinOffsets) -> Action {
        let o = BinOffsets::clamped(offsets.to_array());
        let centre = self.decode(d);
        let (cw, ch) = self.cell_size();
        let inside = |v: f64, extent: u32| v.clamp(0.0, f64::from(extent).next_down());
        let pick = PixelPoint::new(
            inside(centre.pick().x + f64::from(o.pick_dx) * cw, self.image.width),
            inside(centre.pick().y + f64::from(o.pick_dy) * ch, self.image.height),
        );
        let theta = Action::wrap_theta(centre.theta() + f64::from(o.theta) * THETA_BIN_WIDTH);
        let length = (centre.length_m() + f64::from(o.length) * LENGTH_BIN_WIDTH).clamp(MIN_LENGTH_M, MAX_LENGTH_M);
        Action {
            pick,
            theta,
            length_m: length,
        }
    }

    /// A pick cell's width and height, pixels.
    pub fn cell_size(&self) -> (f64, f64) {
        let (_, _, w, h) = self.region.in_pixels(self.image);
        (w / f64::from(PICK_GRID), h / f64::from(PICK_GRID))
    }

    pub fn pick_class(&self, p: PixelPoint) -> Result<PickClass, ActionError> {
        if !(p.is_finite() && self.image.contains(p)) {
            return Err(ActionError::PickOutsideImage {
                x: p.x,
                y: p.y,
                image: self.image,
            });
        }
        let (left, top, width, height) = self.region.in_pixels(self.image);
        PickClass::from_cell(cell_of(p.y - top, height), cell_of(p.x - left, width))
    }

    pub fn pick_cell_centre(&self, c: PickClass) -> PixelPoint {
        let (left, top, _, _) = self.region.in_pixels(self.image);
        let (cw, ch) = self.cell_size();
        PixelPoint::new(
            left + (f64::from(c.col()) + 0.5) * cw,
            top + (f64::from(c.row()) + 0.5) * ch,
        )
    }
}

/// The cell `offset` (pixels from the region's edge) falls in along a region `extent` pixels long;
/// offsets outside the region go to its edge cells. Over the whole image this is the arithmetic
/// the stored labels were made with, to the last bit.
fn cell_of(offset: f64, extent: f64) -> u32 {
    (offset * f64::from(PICK_GRID) / extent)
        .floor()
        .clamp(0.0, f64::from(PICK_GRID - 1)) as u32
}

pub fn theta_bin(theta: f64) -> Result<ThetaBin, ActionError> {
    if !(theta.is_finite() && (0.0..TAU).contains(&theta)) {
        return Err(ActionError::ThetaOutOfRange(theta));
    }
    ThetaBin::new(((theta / THETA_BIN_WIDTH).floor() as u32).min(THETA_BINS - 1))
}

pub fn length_bin(length_m: f64) -> Result<LengthBin, ActionError> {
    if !(length_m.is_finite() && (MIN_LENGTH_M..=MAX_LENGTH_M).contains(&length_m)) {
        return Err(ActionError::LengthOutOfRange(length_m));
    }
    LengthBin::new((((length_m - MIN_LENGTH_M) / LENGTH_BIN_WIDTH).floor() as u32).min(LENGTH_BINS - 1))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const IMG: ImageSize = ImageSize::new(240, 240);

    fn image_sizes() -> impl Strategy<Value = ImageSize> {
        (20u32..1000, 20u32..1000).prop_map(|(w, h)| ImageSize::new(w, h))
    }

    /// The whole image's grid half the time, a grid over a random region the other half.
    fn grids() -> impl Strategy<Value = ActionGrid> {
        let region = (0.0f64..0.4, 0.0f64..0.4, 0.6f64..=1.0, 0.6f64..=1.0)
            .prop_map(|(x0, y0, x1, y1)| PickRegion::new(x0, y0, x1, y1).unwrap());
        let region = prop_oneof![Just(PickRegion::WHOLE_IMAGE), region];
        (image_sizes(), region).prop_map(|(size, r)| ActionGrid::new(size).with_region(r))
    }

    /// The action at fractions `fx`, `fy` of `grid`'s image, or `None` where that point (rounded)
    /// falls outside it.
    fn action_at(grid: &ActionGrid, fx: f64, fy: f64, theta: f64, length: f64) -> Option<Action> {
        let size = grid.image();
        let pick = PixelPoint::new(fx * f64::from(size.width), fy * f64::from(size.height));
        Action::new(size, pick, theta, length).ok()
    }

    /// Whether `p` lies inside `grid`'s pick region.
    fn in_region(grid: &ActionGrid, p: PixelPoint) -> bool {
        let [x0, y0, x1, y1] = grid.region().to_array();
        let (w, h) = (f64::from(grid.image().width), f64::from(grid.image().height));
        (x0 * w..x1 * w).contains(&p.x) && (y0 * h..y1 * h).contains(&p.y)
    }

    proptest! {
        #[test]
        fn decode_of_encode_lands_in_the_same_bins(
            grid in grids(),
            fx in 0.0f64..1.0, fy in 0.0f64..1.0,
            theta in 0.0f64..TAU,
            length in MIN_LENGTH_M..=MAX_LENGTH_M,
        ) {
            let a = action_at(&grid, fx, fy, theta, length);
            prop_assume!(a.is_some());
            let a = a.unwrap();
            let d = grid.encode(&a).unwrap();
            let back = grid.decode(&d);
            prop_assert_eq!(grid.encode(&back).unwrap(), d);
            // The bin centre is within half a bin of the original.
            prop_assert!((back.theta() - a.theta()).abs() <= THETA_BIN_WIDTH / 2.0 + 1e-12);
            prop_assert!((back.length_m() - a.length_m()).abs() <= LENGTH_BIN_WIDTH / 2.0 + 1e-12);
            // Inside the region the cell's centre is within half a cell; outside, the pick went
            // to the nearest edge cell.
            let (cw, ch) = grid.cell_size();
            if in_region(&grid, a.pick()) {
                prop_assert!((back.pick().x - a.pick().x).abs() <= cw / 2.0 + 1e-9);
                prop_assert!((back.pick().y - a.pick().y).abs() <= ch / 2.0 + 1e-9);
            } else {
                let edge = |c: u32| c == 0 || c == PICK_GRID - 1;
                prop_assert!(edge(d.pick.row()) || edge(d.pick.col()), "{:?} not at an edge", d.pick);
            }
        }

        #[test]
        fn bin_centres_round_trip_exactly(grid in grids(), p in 0u32..400, t in 0u32..36, l in 0u32..10) {
            let d = DiscreteAction {
                pick: PickClass::new(p).unwrap(),
                theta: ThetaBin::new(t).unwrap(),
                length: LengthBin::new(l).unwrap(),
            };
            let centre = grid.decode(&d);
            prop_assert_eq!(grid.encode(&centre).unwrap(), d);
            prop_assert_eq!(grid.decode(&grid.encode(&centre).unwrap()), centre);
        }

        #[test]
        fn offsets_give_back_the_action(
            grid in grids(),
            fx in 0.0f64..1.0, fy in 0.0f64..1.0,
            theta in 0.0f64..TAU,
            length in MIN_LENGTH_M..=MAX_LENGTH_M,
        ) {
            let a = action_at(&grid, fx, fy, theta, length);
            prop_assume!(a.is_some_and(|a| in_region(&grid, a.pick())));
            let a = a.unwrap();
            let d = grid.encode(&a).unwrap();
            let o = grid.offsets(&a, &d);
            for v in o.to_array() {
                prop_assert!((-0.5..=0.5).contains(&v), "offset {v} outside its bin");
            }
            let back = grid.decode_with_offsets(&d, &o);
            // Within f32's rounding of the offsets, not a bin's width.
            prop_assert!((back.pick().x - a.pick().x).abs() < 1e-3, "{:?} vs {:?}", back, a);
            prop_assert!((back.pick().y - a.pick().y).abs() < 1e-3);
            let dtheta = (back.theta() - a.theta()).abs();
            prop_assert!(dtheta.min(TAU - dtheta) < 1e-5);
            prop_assert!((back.length_m() - a.length_m()).abs() < 1e-7);
        }

        #[test]
        fn offsets_never_leave_the_image_or_the_ranges(
            grid in grids(),
            p in 0u32..400, t in 0u32..36, l in 0u32..10,
            dx in -3.0f32..3.0, dy in -3.0f32..3.0, dt in -3.0f32..3.0, dl in -3.0f32..3.0,
        ) {
            let img = grid.image();
            let d = DiscreteAction {
                pick: PickClass::new(p).unwrap(),
                theta: ThetaBin::new(t).unwrap(),
                length: LengthBin::new(l).unwrap(),
            };
            let o = BinOffsets { pick_dx: dx, pick_dy: dy, theta: dt, length: dl };
            let a = grid.decode_with_offsets(&d, &o);
            prop_assert!(Action::new(img, a.pick(), a.theta(), a.length_m()).is_ok(), "{:?}", a);
            // Clamped offsets keep the pick in its own cell (or on its far edge).
            let cell = grid.pick_class(a.pick()).unwrap();
            prop_assert!(cell.cell_distance(d.pick) <= 1);
        }

        #[test]
        fn out_of_range_lengths_are_errors(length in prop_oneof![-1.0f64..MIN_LENGTH_M, (MAX_LENGTH_M + 1e-9)..10.0]) {
            prop_assert!(Action::new(IMG, PixelPoint::new(1.0, 1.0), 0.0, length).is_err());
            prop_assert!(length_bin(length).is_err());
        }

        #[test]
        fn out_of_range_thetas_are_errors(theta in prop_oneof![-100.0f64..0.0, TAU..100.0]) {
            prop_assert!(Action::new(IMG, PixelPoint::new(1.0, 1.0), theta, 0.05).is_err());
            prop_assert!(theta_bin(theta).is_err());
        }

        #[test]
        fn picks_outside_the_image_are_errors(x in -500.0f64..500.0, y in -500.0f64..500.0) {
            prop_assume!(!(0.0..240.0).contains(&x) || !(0.0..240.0).contains(&y));
            prop_assert!(Action::new(IMG, PixelPoint::new(x, y), 1.0, 0.05).is_err());
            prop_assert!(ActionGrid::new(IMG).pick_class(PixelPoint::new(x, y)).is_err());
        }

        #[test]
        fn wrapped_thetas_are_in_range(theta in -1e6f64..1e6) {
            let w = Action::wrap_theta(theta);
            prop_assert!((0.0..TAU).contains(&w));
        }
    }

    #[test]
    fn zero_offsets_decode_at_the_centres_and_theta_wraps() {
        let grid = ActionGrid::new(IMG);
        let d = DiscreteAction {
            pick: PickClass::from_cell(3, 7).unwrap(),
            theta: ThetaBin::new(35).unwrap(),
            length: LengthBin::new(9).unwrap(),
        };
        assert_eq!(grid.decode_with_offsets(&d, &BinOffsets::default()), grid.decode(&d));
        // Half a bin past bin 35's centre is 2π itself, which wraps to 0.
        let o = BinOffsets {
            theta: 0.5,
            ..BinOffsets::default()
        };
        assert_eq!(grid.decode_with_offsets(&d, &o).theta(), 0.0);
        // An action just past 0 seen from bin 35 is an offset of about +0.5, not -35.
        let a = Action::new(IMG, PixelPoint::new(90.0, 42.0), 1e-4, 0.15).unwrap();
        assert!((grid.offsets(&a, &d).theta - 0.5).abs() < 1e-3);
        assert_eq!(
            BinOffsets::clamped([f32::NAN, 2.0, -2.0, 0.25]).to_array(),
            [0.0, 0.5, -0.5, 0.25]
        );
    }

    #[test]
    fn a_region_grid_puts_its_cells_inside_the_region() {
        // The pick grid over x in [0, 0.8), y in [0.125, 0.875) of a 240 x 240 image: cells of
        // 9.6 x 9 px starting at (0, 30); the image's centre line y = 120 is row 10's centre.
        let region = PickRegion::new(0.0, 0.125, 0.8, 0.875).unwrap();
        let grid = ActionGrid::new(IMG).with_region(region);
        assert_eq!(grid.cell_size(), (9.6, 9.0));
        let c = grid.pick_class(PixelPoint::new(100.0, 120.0)).unwrap();
        assert_eq!((c.row(), c.col()), (10, 10));
        assert_eq!(
            grid.pick_cell_centre(PickClass::from_cell(10, 0).unwrap()),
            PixelPoint::new(4.8, 124.5)
        );
        // Picks beyond the region, still inside the image, go to the nearest edge cell.
        let far = grid.pick_class(PixelPoint::new(239.0, 2.0)).unwrap();
        assert_eq!((far.row(), far.col()), (0, PICK_GRID - 1));
        assert!(grid.pick_class(PixelPoint::new(240.0, 100.0)).is_err());
        // Without a region it is the paper's grid.
        assert_eq!(ActionGrid::new(IMG).cell_size(), (12.0, 12.0));
        assert!(ActionGrid::new(IMG).region().is_whole_image());
    }

    proptest! {
        #[test]
        fn whole_image_classes_are_the_stored_labels_arithmetic(size in image_sizes(), fx in 0.0f64..1.0, fy in 0.0f64..1.0) {
            // The transitions tables hold labels made by floor(coordinate · 20 / extent).
            let p = PixelPoint::new(fx * f64::from(size.width), fy * f64::from(size.height));
            prop_assume!(size.contains(p));
            let old = |v: f64, extent: u32| ((v * 20.0 / f64::from(extent)).floor() as u32).min(19);
            let c = ActionGrid::new(size).pick_class(p).unwrap();
            prop_assert_eq!((c.row(), c.col()), (old(p.y, size.height), old(p.x, size.width)));
        }
    }

    #[test]
    fn pick_regions_are_validated_and_serialise_as_four_fractions() {
        for bad in [
            [0.5, 0.0, 0.5, 1.0],
            [-0.1, 0.0, 1.0, 1.0],
            [0.0, 0.0, 1.1, 1.0],
            [0.0, 0.6, 1.0, 0.4],
            [f64::NAN, 0.0, 1.0, 1.0],
        ] {
            assert!(PickRegion::try_from(bad).is_err(), "{bad:?} accepted");
            assert!(serde_json::from_str::<PickRegion>(&serde_json::to_string(&bad).unwrap()).is_err());
        }
        let r = PickRegion::new(0.0, 0.125, 0.8, 0.875).unwrap();
        let json = serde_json::to_string(&r).unwrap();
        assert_eq!(json, "[0.0,0.125,0.8,0.875]");
        assert_eq!(serde_json::from_str::<PickRegion>(&json).unwrap(), r);
        // A grid serialised before regions existed reads as the whole image.
        let old: ActionGrid = serde_json::from_str(r#"{"image":{"width":240,"height":240}}"#).unwrap();
        assert_eq!(old, ActionGrid::new(IMG));
    }

    #[test]
    fn nan_is_an_error_everywhere() {
        assert!(Action::new(IMG, PixelPoint::new(f64::NAN, 1.0), 1.0, 0.05).is_err());
        assert!(Action::new(IMG, PixelPoint::new(1.0, 1.0), f64::NAN, 0.05).is_err());
        assert!(Action::new(IMG, PixelPoint::new(1.0, 1.0), 1.0, f64::NAN).is_err());
        assert!(Action::new(IMG, PixelPoint::new(1.0, 1.0), f64::INFINITY, 0.05).is_err());
    }

    #[test]
    fn edges_of_the_ranges() {
        let grid = ActionGrid::new(IMG);
        let a = Action::new(IMG, PixelPoint::new(0.0, 0.0), 0.0, MIN_LENGTH_M).unwrap();
        let d = grid.encode(&a).unwrap();
        assert_eq!((d.pick.index(), d.theta.index(), d.length.index()), (0, 0, 0));
        let b = Action::new(IMG, PixelPoint::new(239.999, 239.999), TAU - 1e-12, MAX_LENGTH_M).unwrap();
        let d = grid.encode(&b).unwrap();
        assert_eq!((d.pick.index(), d.theta.index(), d.length.index()), (399, 35, 9));
        assert!(Action::new(IMG, PixelPoint::new(240.0, 10.0), 0.0, 0.05).is_err());
        assert!(Action::new(IMG, PixelPoint::new(10.0, 10.0), TAU, 0.05).is_err());
        assert!(PickClass::new(400).is_err() && ThetaBin::new(36).is_err() && LengthBin::new(10).is_err());
    }

    #[test]
    fn bin_distances() {
        let t = |i| ThetaBin::new(i).unwrap();
        assert_eq!(t(0).circular_distance(t(35)), 1);
        assert_eq!(t(3).circular_distance(t(5)), 2);
        let p = |r, c| PickClass::from_cell(r, c).unwrap();
        assert_eq!(p(3, 4).cell_distance(p(4, 5)), 1);
        assert_eq!(p(0, 0).cell_distance(p(19, 2)), 19);
        assert_eq!(p(7, 11).row(), 7);
        assert_eq!(p(7, 11).col(), 11);
    }
}
