//! Rope segmentation by colour: which pixels of a camera image show the rope.
//!
//! Each pixel is converted to hue, saturation and value; a per-preset [`ColourRule`] says which
//! colours are rope. Hue and saturation do not change with shading, so a red rope stays red in the
//! shadow of a crossing; the value bounds separate a black rope from its shadowless table and a
//! white rope from a grey clamp. An optional depth test keeps only pixels that stand above the
//! table.

use std::str::FromStr;

use ropeline_schemas::ImageSize;
use serde::{Deserialize, Serialize};

/// Rope colours the segmentation knows (the simulator's rope presets and the paper's ropes).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RopeColour {
    Red,
    WhiteJute,
    BlackCotton,
}

/// Table colours the segmentation knows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TableColour {
    Green,
    White,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum VisionError {
    #[error("unknown rope colour {0:?}; use red, white_jute or black_cotton")]
    UnknownRope(String),
    #[error("unknown table colour {0:?}; use green or white")]
    UnknownTable(String),
    #[error("image buffer has {got} bytes but a {size} {what} image needs {want}")]
    BadBuffer {
        what: &'static str,
        size: ImageSize,
        got: usize,
        want: usize,
    },
}

impl FromStr for RopeColour {
    type Err = VisionError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "red" => Ok(Self::Red),
            "white_jute" => Ok(Self::WhiteJute),
            "black_cotton" => Ok(Self::BlackCotton),
            other => Err(VisionError::UnknownRope(other.to_owned())),
        }
    }
}

impl FromStr for TableColour {
    type Err = VisionError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "green" => Ok(Self::Green),
            "white" => Ok(Self::White),
            other => Err(VisionError::UnknownTable(other.to_owned())),
        }
    }
}

/// A closed interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Range {
    pub min: f32,
    pub max: f32,
}

impl Range {
    pub const fn new(min: f32, max: f32) -> Self {
        Self { min, max }
    }
    fn contains(self, v: f32) -> bool {
        (self.min..=self.max).contains(&v)
    }
}

/// Which colours are rope. Hue in degrees [0, 360), saturation and value in [0, 1].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ColourRule {
    /// Hue interval; `min > max` wraps through 0° (e.g. 340°..20° for red). `None`: any hue.
    pub hue_deg: Option<Range>,
    pub saturation: Range,
    pub value: Range,
}

impl ColourRule {
    /// The rule for a rope on a table.
    pub fn for_presets(rope: RopeColour, table: TableColour) -> Self {
        match (rope, table) {
            (RopeColour::Red, _) => Self {
                hue_deg: Some(Range::new(330.0, 25.0)),
                saturation: Range::new(0.35, 1.0),
                value: Range::new(0.12, 1.0),
            },
            // Jute is a pale straw colour: little saturation, warm hue, bright.
            (RopeColour::WhiteJute, TableColour::Green) => Self {
                hue_deg: None,
                saturation: Range::new(0.0, 0.45),
                value: Range::new(0.55, 1.0),
            },
            (RopeColour::WhiteJute, TableColour::White) => Self {
                hue_deg: Some(Range::new(15.0, 65.0)),
                saturation: Range::new(0.12, 0.6),
                value: Range::new(0.3, 1.0),
            },
            (RopeColour::BlackCotton, _) => Self {
                hue_deg: None,
                saturation: Range::new(0.0, 1.0),
                value: Range::new(0.0, 0.22),
            },
        }
    }

    pub fn matches(&self, [r, g, b]: [u8; 3]) -> bool {
        let (h, s, v) = hsv(r, g, b);
        let hue_ok = match self.hue_deg {
            None => true,
            Some(range) if range.min <= range.max => range.contains(h),
            Some(range) => h >= range.min || h <= range.max,
        };
        hue_ok && self.saturation.contains(s) && self.value.contains(v)
    }
}

/// Hue (degrees), saturation, value of an sRGB pixel.
fn hsv(r: u8, g: u8, b: u8) -> (f32, f32, f32) {
    let (r, g, b) = (f32::from(r) / 255.0, f32::from(g) / 255.0, f32::from(b) / 255.0);
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let delta = max - min;
    let s = if max > 0.0 { delta / max } else { 0.0 };
    let h = if delta <= f32::EPSILON {
        0.0
    } else if max == r {
        60.0 * ((g - b) / delta).rem_euclid(6.0)
    } else if max == g {
        60.0 * ((b - r) / delta + 2.0)
    } else {
        60.0 * ((r - g) / delta + 4.0)
    };
    (h, s, max)
}

/// How to segment: the colour rule, and optionally a depth test.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SegmentConfig {
    pub colour: ColourRule,
    /// With a depth image: a rope pixel must be at least this much nearer the camera than the
    /// table (the median depth of the image), metres. `None` ignores depth.
    pub min_height_above_table_m: Option<f32>,
}

impl SegmentConfig {
    pub fn for_presets(rope: RopeColour, table: TableColour) -> Self {
        Self {
            colour: ColourRule::for_presets(rope, table),
            min_height_above_table_m: None,
        }
    }
}

/// Which pixels are rope: one flag per pixel, row-major from the top-left.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RopeMask {
    size: ImageSize,
    flags: Vec<bool>,
}

impl RopeMask {
    pub fn size(&self) -> ImageSize {
        self.size
    }

    pub fn flags(&self) -> &[bool] {
        &self.flags
    }

    /// Number of rope pixels.
    pub fn count(&self) -> usize {
        self.flags.iter().filter(|&&f| f).count()
    }

    /// The rope pixels as `(x, y)` column and row indices, row-major order.
    pub fn pixels(&self) -> impl Iterator<Item = (u32, u32)> + '_ {
        let w = self.size.width.max(1) as usize;
        self.flags
            .iter()
            .enumerate()
            .filter(|(_, f)| **f)
            .map(move |(i, _)| ((i % w) as u32, (i / w) as u32))
    }

    /// Intersection over union with another mask of the same layout; 1.0 when both are empty.
    pub fn iou(&self, other: &[bool]) -> f64 {
        let (mut inter, mut union) = (0u64, 0u64);
        for (&a, &b) in self.flags.iter().zip(other) {
            inter += u64::from(a && b);
            union += u64::from(a || b);
        }
        if union == 0 { 1.0 } else { inter as f64 / union as f64 }
    }
}

/// Segments an `rgb8` image (`width * height * 3` bytes).
pub fn segment(rgb: &[u8], size: ImageSize, config: &SegmentConfig) -> Result<RopeMask, VisionError> {
    check_len("rgb8", size, rgb.len(), 3)?;
    let mut memo = ColourMemo::new(config.colour);
    let flags = rgb.chunks_exact(3).map(|p| memo.matches([p[0], p[1], p[2]])).collect();
    Ok(RopeMask { size, flags })
}

/// [`ColourRule::matches`] with its last answers remembered by colour. A camera image of a rope
/// on a table holds few distinct colours (the table lit and in shadow, the rope's shades), and
/// the HSV conversion, with its divisions, was most of the collector's segmentation time; a
/// remembered answer is the rule's own, so the mask is unchanged.
struct ColourMemo {
    rule: ColourRule,
    /// `VALID | rgb << 1 | answer`, indexed by a hash of `rgb`; 0 is an empty slot.
    slots: [u32; MEMO_SLOTS],
}

const MEMO_SLOTS: usize = 256;
const MEMO_VALID: u32 = 1 << 31;

impl ColourMemo {
    fn new(rule: ColourRule) -> Self {
        Self {
            rule,
            slots: [0; MEMO_SLOTS],
        }
    }

    fn matches(&mut self, [r, g, b]: [u8; 3]) -> bool {
        let rgb = u32::from(r) << 16 | u32::from(g) << 8 | u32::from(b);
        let slot = (rgb.wrapping_mul(0x9E37_79B1) >> 24) as usize % MEMO_SLOTS;
        let key = MEMO_VALID | rgb << 1;
        let entry = self.slots[slot];
        if entry & !1 == key {
            return entry & 1 == 1;
        }
        let answer = self.rule.matches([r, g, b]);
        self.slots[slot] = key | u32::from(answer);
        answer
    }
}

/// Segments with colour and, if the config asks for it, depth (metres from the camera, one per pixel).
pub fn segment_with_depth(
    rgb: &[u8],
    depth_m: &[f32],
    size: ImageSize,
    config: &SegmentConfig,
) -> Result<RopeMask, VisionError> {
    let mut mask = segment(rgb, size, config)?;
    let Some(min_height) = config.min_height_above_table_m else {
        return Ok(mask);
    };
    check_len("32FC1", size, depth_m.len(), 1)?;
    let Some(table) = median_finite(depth_m) else {
        return Ok(mask);
    };
    for (flag, &d) in mask.flags.iter_mut().zip(depth_m) {
        *flag &= d.is_finite() && d <= table - min_height;
    }
    Ok(mask)
}

fn check_len(what: &'static str, size: ImageSize, got: usize, per_pixel: usize) -> Result<(), VisionError> {
    let want = size.pixel_count() as usize * per_pixel;
    if got == want {
        Ok(())
    } else {
        Err(VisionError::BadBuffer { what, size, got, want })
    }
}

fn median_finite(values: &[f32]) -> Option<f32> {
    let mut v: Vec<f32> = values.iter().copied().filter(|d| d.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    let mid = v.len() / 2;
    let (_, m, _) = v.select_nth_unstable_by(mid, f32::total_cmp);
    Some(*m)
}

/// The paper's reset threshold: 1000 rope pixels at 640×480, scaled by the image's pixel count.
pub fn reset_threshold_pixels(size: ImageSize) -> usize {
    const PAPER_PIXELS: f64 = 640.0 * 480.0;
    (1000.0 * size.pixel_count() as f64 / PAPER_PIXELS).round() as usize
}

#[cfg(test)]
mod tests {
    use super::*;

    const SIZE: ImageSize = ImageSize::new(4, 1);

    fn image(pixels: &[[u8; 3]]) -> Vec<u8> {
        pixels.iter().flatten().copied().collect()
    }

    #[test]
    fn red_rope_is_found_in_light_and_shadow_but_not_the_table_or_clamp() {
        let cfg = SegmentConfig::for_presets(RopeColour::Red, TableColour::Green);
        let rgb = image(&[[200, 30, 25], [90, 12, 14], [40, 140, 50], [128, 128, 128]]);
        let mask = segment(&rgb, SIZE, &cfg).unwrap();
        assert_eq!(mask.flags(), &[true, true, false, false]);
        assert_eq!(mask.count(), 2);
        assert_eq!(mask.pixels().collect::<Vec<_>>(), vec![(0, 0), (1, 0)]);
    }

    #[test]
    fn black_rope_on_white_table_excludes_grey_clamp() {
        let cfg = SegmentConfig::for_presets(RopeColour::BlackCotton, TableColour::White);
        let rgb = image(&[[20, 20, 22], [235, 235, 230], [128, 128, 128], [35, 30, 30]]);
        assert_eq!(segment(&rgb, SIZE, &cfg).unwrap().flags(), &[true, false, false, true]);
    }

    #[test]
    fn jute_on_green_excludes_grey_clamp_and_table() {
        let cfg = SegmentConfig::for_presets(RopeColour::WhiteJute, TableColour::Green);
        let rgb = image(&[[225, 205, 160], [40, 140, 50], [110, 110, 110], [180, 165, 130]]);
        assert_eq!(segment(&rgb, SIZE, &cfg).unwrap().flags(), &[true, false, false, true]);
    }

    #[test]
    fn depth_keeps_only_pixels_above_the_table() {
        let mut cfg = SegmentConfig::for_presets(RopeColour::Red, TableColour::Green);
        cfg.min_height_above_table_m = Some(0.003);
        let size = ImageSize::new(5, 1);
        let rgb = image(&[
            [200, 30, 25],
            [200, 30, 25],
            [40, 140, 50],
            [40, 140, 50],
            [40, 140, 50],
        ]);
        let depth = [0.99, 1.0, 1.0, 1.0, 1.0];
        assert_eq!(
            segment_with_depth(&rgb, &depth, size, &cfg).unwrap().flags(),
            &[true, false, false, false, false]
        );
    }

    #[test]
    fn wrong_buffer_sizes_are_errors() {
        let cfg = SegmentConfig::for_presets(RopeColour::Red, TableColour::Green);
        assert!(matches!(
            segment(&[0; 5], SIZE, &cfg),
            Err(VisionError::BadBuffer { .. })
        ));
        let mut cfg = cfg;
        cfg.min_height_above_table_m = Some(0.01);
        assert!(segment_with_depth(&[0; 12], &[1.0; 3], SIZE, &cfg).is_err());
    }

    #[test]
    fn threshold_scales_with_resolution_and_names_parse() {
        assert_eq!(reset_threshold_pixels(ImageSize::new(640, 480)), 1000);
        assert_eq!(reset_threshold_pixels(ImageSize::new(240, 240)), 188);
        assert_eq!("white_jute".parse::<RopeColour>().unwrap(), RopeColour::WhiteJute);
        assert!("blue".parse::<RopeColour>().is_err());
        assert!("wood".parse::<TableColour>().is_err());
    }

    #[test]
    fn remembered_answers_are_the_rules_own_for_every_preset() {
        // A palette of 1,000 colours over 256 slots: answers are remembered, overwritten by
        // colliding colours and looked up again, in a pseudo-random order.
        let mut state = 0x2545_f491_4f6c_dd1d_u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let palette: Vec<[u8; 3]> = (0..1000)
            .map(|_| next().to_le_bytes()[..3].try_into().unwrap())
            .collect();
        let pixels: Vec<[u8; 3]> = (0..50_000).map(|_| palette[next() as usize % palette.len()]).collect();
        for (rope, table) in [
            (RopeColour::Red, TableColour::Green),
            (RopeColour::WhiteJute, TableColour::Green),
            (RopeColour::WhiteJute, TableColour::White),
            (RopeColour::BlackCotton, TableColour::White),
        ] {
            let cfg = SegmentConfig::for_presets(rope, table);
            let size = ImageSize::new(pixels.len() as u32, 1);
            let mask = segment(&image(&pixels), size, &cfg).unwrap();
            let direct: Vec<bool> = pixels.iter().map(|&p| cfg.colour.matches(p)).collect();
            assert_eq!(mask.flags(), direct.as_slice(), "{rope:?} on {table:?}");
            assert!(
                direct.iter().any(|&f| f) && direct.iter().any(|&f| !f),
                "{rope:?}: both answers occur"
            );
        }
    }

    #[test]
    fn iou_of_masks() {
        let cfg = SegmentConfig::for_presets(RopeColour::Red, TableColour::Green);
        let rgb = image(&[[200, 30, 25], [90, 12, 14], [40, 140, 50], [128, 128, 128]]);
        let mask = segment(&rgb, SIZE, &cfg).unwrap();
        assert_eq!(mask.iou(&[true, true, false, false]), 1.0);
        assert!((mask.iou(&[true, false, true, false]) - 1.0 / 3.0).abs() < 1e-12);
    }
}
