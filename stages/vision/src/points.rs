//! A fixed-size, evenly spread point set of a rope mask, for registration (TPS-RPM).
//!
//! Farthest-point sampling over the mask's pixel centres: start at the first rope pixel in
//! row-major order, then repeatedly take the pixel farthest from every point taken so far (ties go
//! to the earliest pixel). The result is deterministic, spreads points evenly along the rope
//! whatever its shape, and always has `count` points when the mask has any pixel (a mask with fewer
//! pixels than `count` repeats its pixels in order). An empty mask gives an empty set.

use crate::segment::RopeMask;

/// Default number of points per frame (TPS-RPM works well with ~50–100 points per rope).
pub const DEFAULT_POINT_COUNT: usize = 64;

/// Samples `count` points of `mask` as `[x0, y0, x1, y1, ...]`, pixel centres in image pixels.
pub fn sample_points(mask: &RopeMask, count: usize) -> Vec<f32> {
    let pixels: Vec<[f64; 2]> = mask
        .pixels()
        .map(|(x, y)| [f64::from(x) + 0.5, f64::from(y) + 0.5])
        .collect();
    if pixels.is_empty() || count == 0 {
        return Vec::new();
    }
    let chosen = if pixels.len() <= count {
        cycle(pixels.len(), count)
    } else {
        farthest_point_order(&pixels, count)
    };
    // Pixel centres are below 2^24, so they are exact in f32.
    chosen
        .into_iter()
        .flat_map(|i| [pixels[i][0] as f32, pixels[i][1] as f32])
        .collect()
}

fn cycle(available: usize, count: usize) -> Vec<usize> {
    (0..count).map(|i| i % available).collect()
}

/// Farthest-point sampling: the indices of `min(count, points.len())` points in the order taken,
/// starting at index 0 and then always the point farthest from every point taken so far (ties go
/// to the earliest index). Applied to a set that is itself a farthest-point sample (as
/// [`sample_points`] returns), it gives back that set's first `count` points, so a registration
/// that resamples its input (see [`crate::tps_rpm::TpsRpmConfig::max_points`]) sees the same
/// points as one given `count` points in the first place.
pub fn farthest_point_order(points: &[[f64; 2]], count: usize) -> Vec<usize> {
    let count = count.min(points.len());
    let mut nearest = vec![f64::INFINITY; points.len()];
    let mut chosen = Vec::with_capacity(count);
    let mut next = 0usize;
    for _ in 0..count {
        chosen.push(next);
        let [cx, cy] = points[next];
        let mut best = (0usize, -1.0f64);
        for (i, (&[x, y], d)) in points.iter().zip(nearest.iter_mut()).enumerate() {
            let dist = (x - cx) * (x - cx) + (y - cy) * (y - cy);
            if dist < *d {
                *d = dist;
            }
            if *d > best.1 {
                best = (i, *d);
            }
        }
        next = best.0;
    }
    chosen
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::segment::{SegmentConfig, segment};
    use crate::{RopeColour, TableColour};
    use ropeline_schemas::ImageSize;

    fn mask_of(size: ImageSize, on: impl Fn(u32, u32) -> bool) -> RopeMask {
        let config = SegmentConfig::for_presets(RopeColour::Red, TableColour::Green);
        let mut rgb = Vec::new();
        for y in 0..size.height {
            for x in 0..size.width {
                rgb.extend_from_slice(if on(x, y) { &[200, 20, 20] } else { &[40, 140, 40] });
            }
        }
        segment(&rgb, size, &config).unwrap()
    }

    #[test]
    fn points_are_fixed_size_on_the_mask_and_spread() {
        let size = ImageSize::new(100, 20);
        let mask = mask_of(size, |_, y| y == 10);
        let pts = sample_points(&mask, 10);
        assert_eq!(pts.len(), 20);
        let mut xs: Vec<f32> = pts.chunks(2).map(|p| p[0]).collect();
        assert!(pts.chunks(2).all(|p| p[1] == 10.5));
        xs.sort_by(f32::total_cmp);
        let gaps: Vec<f32> = xs.windows(2).map(|w| w[1] - w[0]).collect();
        assert!(gaps.iter().all(|&g| (5.0..=16.0).contains(&g)), "{gaps:?}");
        assert_eq!(sample_points(&mask, 10), pts, "deterministic");
    }

    #[test]
    fn farthest_point_order_of_a_sample_is_its_prefix() {
        let size = ImageSize::new(60, 40);
        let mask = mask_of(size, |x, y| (x + 2 * y) % 7 < 3);
        let flat = sample_points(&mask, 40);
        let pts: Vec<[f64; 2]> = flat.chunks(2).map(|p| [f64::from(p[0]), f64::from(p[1])]).collect();
        assert_eq!(farthest_point_order(&pts, 12), (0..12).collect::<Vec<_>>());
        assert_eq!(farthest_point_order(&pts, 100).len(), 40);
        assert!(farthest_point_order(&[], 3).is_empty());
    }

    #[test]
    fn small_and_empty_masks() {
        let size = ImageSize::new(4, 4);
        assert!(sample_points(&mask_of(size, |_, _| false), 8).is_empty());
        let one = sample_points(&mask_of(size, |x, y| x == 1 && y == 2), 3);
        assert_eq!(one, vec![1.5, 2.5, 1.5, 2.5, 1.5, 2.5]);
    }
}
