//! The paper's pick-snapping rule (Section IV-D): "a pick that does not land on the rope is moved to
//! the nearest rope pixel". Only the pick moves; the direction θ and the length stay as predicted.
//!
//! The rope pixels come from the segmentation of the current image
//! ([`ropeline_vision::segment::segment`]), never from the simulator's ground truth, so the rule
//! works the same on a real robot's camera.

use ropeline_schemas::{Action, ImageSize, PixelPoint};
use ropeline_vision::segment::RopeMask;

/// What the rule did to a pick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Snapped {
    /// The pick pixel is a rope pixel: the action is unchanged.
    OnRope(Action),
    /// The pick missed the rope and was moved to the centre of the nearest rope pixel; `moved_px`
    /// is how far it moved, in pixels.
    Moved { action: Action, moved_px: f64 },
    /// The mask has no rope pixel at all: the action is returned unchanged (it will lift nothing).
    NoRope(Action),
}

impl Snapped {
    /// The action to execute, whichever case applies.
    pub fn action(&self) -> Action {
        match *self {
            Self::OnRope(a) | Self::Moved { action: a, .. } | Self::NoRope(a) => a,
        }
    }
}

/// Applies the rule to `action` with the rope pixels of `mask` (the segmentation of the image the
/// action was predicted for). The pick pixel is the pixel that contains the pick point
/// (`floor` of its coordinates); a moved pick lands on the nearest rope pixel's centre (Euclidean
/// distance from the pick point to pixel centres; ties go to the first pixel in row-major order).
pub fn snap_pick(action: &Action, mask: &RopeMask) -> Snapped {
    snap_with_flags(action, mask.size(), mask.flags())
}

fn snap_with_flags(action: &Action, size: ImageSize, flags: &[bool]) -> Snapped {
    let pick = action.pick();
    let w = size.width as usize;
    let (px, py) = (pick.x.floor() as usize, pick.y.floor() as usize);
    if px < w && py < size.height as usize && flags.get(py * w + px).copied().unwrap_or(false) {
        return Snapped::OnRope(*action);
    }
    let mut best: Option<(f64, PixelPoint)> = None;
    for (i, _) in flags.iter().enumerate().filter(|(_, f)| **f) {
        let centre = PixelPoint::new((i % w) as f64 + 0.5, (i / w) as f64 + 0.5);
        let d2 = (centre.x - pick.x).powi(2) + (centre.y - pick.y).powi(2);
        if best.is_none_or(|(b, _)| d2 < b) {
            best = Some((d2, centre));
        }
    }
    let Some((d2, centre)) = best else {
        return Snapped::NoRope(*action);
    };
    // A pixel centre of a mask of this image's size is always inside it, and θ and the length were
    // valid already: the constructor cannot fail; if it ever did, keeping the action is the safe
    // fallback.
    match Action::new(size, centre, action.theta(), action.length_m()) {
        Ok(moved) => Snapped::Moved {
            action: moved,
            moved_px: d2.sqrt(),
        },
        Err(_) => Snapped::NoRope(*action),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ropeline_vision::segment::{RopeColour, SegmentConfig, TableColour, segment};

    const SIZE: ImageSize = ImageSize::new(40, 30);
    const ROPE: [u8; 3] = [200, 30, 25];
    const TABLE: [u8; 3] = [52, 128, 70];

    /// A red-rope mask from a hand-made image: `rope(x, y)` says which pixels are rope.
    fn mask(rope: impl Fn(u32, u32) -> bool) -> RopeMask {
        let mut rgb = Vec::new();
        for y in 0..SIZE.height {
            for x in 0..SIZE.width {
                rgb.extend_from_slice(if rope(x, y) { &ROPE } else { &TABLE });
            }
        }
        let cfg = SegmentConfig::for_presets(RopeColour::Red, TableColour::Green);
        segment(&rgb, SIZE, &cfg).unwrap()
    }

    /// A diagonal band and a separate blob.
    fn hand_made() -> RopeMask {
        mask(|x, y| {
            let band = (x as i32 - y as i32 - 5).abs() <= 1 && x < 30;
            let blob = (34..37).contains(&x) && (3..6).contains(&y);
            band || blob
        })
    }

    fn act(x: f64, y: f64) -> Action {
        Action::new(SIZE, PixelPoint::new(x, y), 1.25, 0.07).unwrap()
    }

    fn brute_force_min(mask: &RopeMask, p: PixelPoint) -> f64 {
        mask.pixels()
            .map(|(x, y)| PixelPoint::new(f64::from(x) + 0.5, f64::from(y) + 0.5).distance(p))
            .fold(f64::INFINITY, f64::min)
    }

    #[test]
    fn the_hand_made_mask_is_what_it_says() {
        let m = hand_made();
        assert!(m.count() > 60);
        assert!(m.flags()[10 * 40 + 15]); // (15, 10) is on the band
        assert!(!m.flags()[0]);
    }

    #[test]
    fn off_rope_picks_move_to_the_nearest_rope_pixel() {
        let m = hand_made();
        let mut moved = 0;
        for y in 0..SIZE.height {
            for x in 0..SIZE.width {
                for (fx, fy) in [(0.5, 0.5), (0.1, 0.9), (0.99, 0.01)] {
                    let p = PixelPoint::new(f64::from(x) + fx, f64::from(y) + fy);
                    let a = act(p.x, p.y);
                    match snap_pick(&a, &m) {
                        Snapped::OnRope(b) => {
                            assert!(m.flags()[(y * SIZE.width + x) as usize]);
                            assert_eq!(b, a);
                        }
                        Snapped::Moved { action: b, moved_px } => {
                            assert!(!m.flags()[(y * SIZE.width + x) as usize]);
                            moved += 1;
                            let q = b.pick();
                            // On a rope pixel's centre.
                            assert_eq!((q.x.fract(), q.y.fract()), (0.5, 0.5));
                            assert!(m.flags()[(q.y as u32 * SIZE.width + q.x as u32) as usize]);
                            // No rope pixel is nearer.
                            let best = brute_force_min(&m, p);
                            assert!(
                                (q.distance(p) - best).abs() < 1e-9,
                                "{p:?} → {q:?}: {} vs {best}",
                                q.distance(p)
                            );
                            assert!((moved_px - best).abs() < 1e-9);
                            // θ and length unchanged.
                            assert_eq!((b.theta(), b.length_m()), (a.theta(), a.length_m()));
                        }
                        Snapped::NoRope(_) => panic!("mask has rope pixels"),
                    }
                }
            }
        }
        assert!(moved > 1000);
    }

    #[test]
    fn a_pick_near_the_blob_goes_to_the_blob_not_the_band() {
        let m = hand_made();
        let s = snap_pick(&act(38.2, 4.4), &m);
        assert_eq!(s.action().pick(), PixelPoint::new(36.5, 4.5));
    }

    #[test]
    fn on_rope_picks_stay_exactly() {
        let m = hand_made();
        let a = act(15.3, 10.7);
        assert_eq!(snap_pick(&a, &m), Snapped::OnRope(a));
    }

    #[test]
    fn an_empty_mask_leaves_the_action() {
        let m = mask(|_, _| false);
        let a = act(3.0, 4.0);
        assert_eq!(snap_pick(&a, &m), Snapped::NoRope(a));
        assert_eq!(snap_pick(&a, &m).action(), a);
    }
}
