//! Shard samples as the spatial model's training pairs: the recorded action in the heads' classes,
//! the pick mask (the rope in the current image), the shift augmentation, and the pairs where
//! nothing moved, which are dropped and counted.

use ropeline_schemas::{Action, ImageSize, PickRegion};
use ropeline_shard::Sample;
use ropeline_vision::{SegmentConfig, segment};
use serde::{Deserialize, Serialize};

use super::augment::{Shift, shift_pair};
use super::labels::{action_of_sample, label_of_action};
use super::{PairInput, SpatialConfig, SpatialLabel};

/// A channel difference above this counts the pixel as changed between the two images.
const CHANGED_LEVEL: u8 = 24;

/// One pair ready for the network.
#[derive(Debug, Clone)]
pub struct Pair {
    pub current: Vec<u8>,
    pub goal: Vec<u8>,
    pub mask: Vec<bool>,
    pub label: SpatialLabel,
    /// The recorded action in the input image's pixels (before any shift).
    pub action: Action,
}

impl Pair {
    pub fn input(&self) -> PairInput<'_> {
        PairInput {
            current: &self.current,
            goal: &self.goal,
            pick_mask: Some(&self.mask),
        }
    }
}

/// How many pairs were kept, dropped and shifted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct PairCounts {
    pub kept: u64,
    /// Dropped: the two images differ in fewer than `min_changed_pixels` pixels.
    pub unmoved: u64,
    pub shifted: u64,
    /// A shift was drawn but would have pushed part of the scene out of view.
    pub shift_refused: u64,
}

/// Pixels whose colour differs between two images of the same size.
pub fn changed_pixels(a: &[u8], b: &[u8]) -> usize {
    a.chunks_exact(3)
        .zip(b.chunks_exact(3))
        .filter(|(p, q)| p.iter().zip(q.iter()).any(|(x, y)| x.abs_diff(*y) > CHANGED_LEVEL))
        .count()
}

/// The rope pixels of `image`, grown by one pixel (resizing blends the rope's edge into the table),
/// with `must` allowed too (the recorded pick, which may lie on that blended edge).
pub fn pick_mask(image: &[u8], side: usize, seg: &SegmentConfig, must: Option<(u16, u16)>) -> Vec<bool> {
    let flags = segment(image, ImageSize::new(side as u32, side as u32), seg)
        .map(|m| m.flags().to_vec())
        .unwrap_or_else(|_| vec![true; side * side]);
    let mut grown = flags.clone();
    for y in 0..side {
        for x in 0..side {
            if flags[y * side + x] {
                for (dx, dy) in [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)] {
                    let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                    if (0..side as i64).contains(&nx) && (0..side as i64).contains(&ny) {
                        grown[ny as usize * side + nx as usize] = true;
                    }
                }
            }
        }
    }
    if let Some((x, y)) = must {
        grown[usize::from(y) * side + usize::from(x)] = true;
    }
    grown
}

/// What [`prepare`] needs besides the sample.
#[derive(Debug, Clone, Copy)]
pub struct PairRules<'a> {
    pub model: &'a SpatialConfig,
    /// The shard set's pick region (its classes' grid).
    pub region: PickRegion,
    pub segment: &'a SegmentConfig,
    pub min_changed_pixels: usize,
}

/// The sample as a pair, shifted by `shift` where the shift keeps the scene in view; `None` (and
/// counted) when nothing moved.
pub fn prepare(sample: Sample, rules: &PairRules<'_>, shift: Option<Shift>, counts: &mut PairCounts) -> Option<Pair> {
    let side = rules.model.input_size as usize;
    if changed_pixels(&sample.before, &sample.after) < rules.min_changed_pixels {
        counts.unmoved += 1;
        return None;
    }
    let action = action_of_sample(&sample.label, &sample.offsets, rules.region, rules.model.input_size);
    let image = ImageSize::new(rules.model.input_size, rules.model.input_size);
    let mut label = label_of_action(&action, image, rules.model);
    let (mut current, mut goal) = (sample.before, sample.after);
    if let Some(shift) = shift.filter(|s| s.dx != 0 || s.dy != 0) {
        match shift_pair(&current, &goal, side, label, shift) {
            Some(moved) => {
                (current, goal, label) = (moved.current, moved.goal, moved.label);
                counts.shifted += 1;
            }
            None => counts.shift_refused += 1,
        }
    }
    counts.kept += 1;
    let mask = pick_mask(&current, side, rules.segment, Some(label.pick));
    Some(Pair {
        current,
        goal,
        mask,
        label,
        action,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn changed_pixels_ignore_small_differences() {
        let a = vec![100u8; 12];
        let mut b = a.clone();
        b[0] = 110;
        assert_eq!(changed_pixels(&a, &b), 0);
        b[4] = 200;
        b[11] = 0;
        assert_eq!(changed_pixels(&a, &b), 2);
    }
}
