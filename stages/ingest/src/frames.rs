//! Per-frame perception (mask, pixel count, point set, thumbnail) and the per-transition quality
//! measures computed from two frames' masks.

use ropeline_schemas::ImageSize;
use ropeline_vision::{
    RopeMask, SegmentConfig, VisionError, reset_threshold_pixels, sample_points, segment, segment_with_depth, thumbnail,
};

/// What ingest derives from one RGB frame.
#[derive(Debug, Clone)]
pub struct Perceived {
    pub mask: RopeMask,
    pub points: Vec<f32>,
    pub thumbnail: Vec<u8>,
    pub image_hash: [u8; 32],
}

/// Segments by colour, and by height above the table where the frame has a `32FC1` depth image
/// (little-endian f32 metres from the camera) and `seg` asks for it.
pub fn perceive(
    rgb: &[u8],
    depth_32fc1: Option<&[u8]>,
    size: ImageSize,
    seg: &SegmentConfig,
    point_count: usize,
) -> Result<Perceived, VisionError> {
    let mask = match depth_32fc1 {
        Some(bytes) if seg.min_height_above_table_m.is_some() => {
            let depth: Vec<f32> = bytes
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            segment_with_depth(rgb, &depth, size, seg)?
        }
        _ => segment(rgb, size, seg)?,
    };
    let points = sample_points(&mask, point_count);
    let thumbnail = thumbnail(rgb, size)?;
    Ok(Perceived {
        mask,
        points,
        thumbnail,
        image_hash: *blake3::hash(rgb).as_bytes(),
    })
}

/// The mask as the store keeps it: width*height bits, row-major, least-significant bit first.
pub fn mask_bits(mask: &RopeMask) -> Vec<u8> {
    let flags = mask.flags();
    let mut out = vec![0u8; flags.len().div_ceil(8)];
    for (i, _) in flags.iter().enumerate().filter(|(_, f)| **f) {
        out[i / 8] |= 1 << (i % 8);
    }
    out
}

/// Mean distance, pixels, from each rope pixel of `after` to the nearest rope pixel of `before`
/// (exact Euclidean distance transform). 0 when `after` is empty; the image diagonal when only
/// `before` is empty.
pub fn displacement_px(before: &RopeMask, after: &RopeMask) -> f32 {
    let size = before.size();
    let count = after.count();
    if count == 0 {
        return 0.0;
    }
    if before.count() == 0 || after.size() != size {
        return (f64::from(size.width).hypot(f64::from(size.height))) as f32;
    }
    let dist2 = edt_squared(before.flags(), size.width as usize, size.height as usize);
    let sum: f64 = after
        .flags()
        .iter()
        .zip(&dist2)
        .filter(|(f, _)| **f)
        .map(|(_, d)| f64::from(*d).sqrt())
        .sum();
    (sum / count as f64) as f32
}

/// Whether any rope pixel of `mask` lies within `radius` pixels of `(x, y)`.
pub fn rope_near(mask: &RopeMask, x: f64, y: f64, radius: f32) -> bool {
    let r = f64::from(radius.max(0.0));
    let size = mask.size();
    let (w, h) = (i64::from(size.width), i64::from(size.height));
    let (x0, x1) = (((x - r).floor() as i64).max(0), ((x + r).ceil() as i64).min(w - 1));
    let (y0, y1) = (((y - r).floor() as i64).max(0), ((y + r).ceil() as i64).min(h - 1));
    let flags = mask.flags();
    (y0..=y1).any(|py| {
        (x0..=x1).any(|px| {
            let (cx, cy) = (px as f64 + 0.5 - x, py as f64 + 0.5 - y);
            flags[(py * w + px) as usize] && cx * cx + cy * cy <= (r + 0.5) * (r + 0.5)
        })
    })
}

/// Whether the rope left the workspace: fewer rope pixels than the paper's reset threshold.
pub fn left_workspace(mask: &RopeMask) -> bool {
    mask.count() < reset_threshold_pixels(mask.size())
}

/// Squared Euclidean distance of every pixel to the nearest set pixel (Felzenszwalb & Huttenlocher).
fn edt_squared(set: &[bool], w: usize, h: usize) -> Vec<f32> {
    const INF: f32 = 1e20;
    let mut grid: Vec<f32> = set.iter().map(|&s| if s { 0.0 } else { INF }).collect();
    let mut line = vec![0f32; w.max(h)];
    let mut out = vec![0f32; w.max(h)];
    for x in 0..w {
        for y in 0..h {
            line[y] = grid[y * w + x];
        }
        edt_1d(&line[..h], &mut out[..h]);
        for y in 0..h {
            grid[y * w + x] = out[y];
        }
    }
    for y in 0..h {
        line[..w].copy_from_slice(&grid[y * w..(y + 1) * w]);
        edt_1d(&line[..w], &mut out[..w]);
        grid[y * w..(y + 1) * w].copy_from_slice(&out[..w]);
    }
    grid
}

fn edt_1d(f: &[f32], d: &mut [f32]) {
    let n = f.len();
    if n == 0 {
        return;
    }
    let mut v = vec![0usize; n];
    let mut z = vec![0f32; n + 1];
    let mut k = 0usize;
    z[0] = f32::NEG_INFINITY;
    z[1] = f32::INFINITY;
    for q in 1..n {
        loop {
            let p = v[k];
            let s = ((f[q] + (q * q) as f32) - (f[p] + (p * p) as f32)) / (2.0 * (q as f32 - p as f32));
            if s <= z[k] && k > 0 {
                k -= 1;
                continue;
            }
            if s <= z[k] {
                // k == 0: replace the only parabola.
                v[0] = q;
                z[0] = f32::NEG_INFINITY;
                z[1] = f32::INFINITY;
                break;
            }
            k += 1;
            v[k] = q;
            z[k] = s;
            z[k + 1] = f32::INFINITY;
            break;
        }
    }
    k = 0;
    for (q, dq) in d.iter_mut().enumerate() {
        while z[k + 1] < q as f32 {
            k += 1;
        }
        let p = v[k];
        let dx = q as f32 - p as f32;
        *dq = dx * dx + f[p];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ropeline_vision::{RopeColour, TableColour};

    #[test]
    fn depth_removes_rope_coloured_pixels_lying_on_the_table() {
        let size = ImageSize::new(4, 1);
        let rgb: Vec<u8> = [[200, 20, 20], [200, 20, 20], [40, 140, 40], [40, 140, 40]].concat();
        // 1 m to the table; pixel 0 is 1 cm above it, pixel 1 (red paint on the table) is not.
        let depth: Vec<u8> = [0.99f32, 1.0, 1.0, 1.0].iter().flat_map(|d| d.to_le_bytes()).collect();
        let mut seg = SegmentConfig::for_presets(RopeColour::Red, TableColour::Green);
        let colour_only = perceive(&rgb, Some(&depth), size, &seg, 4).unwrap();
        assert_eq!(colour_only.mask.count(), 2, "depth is ignored unless asked for");
        seg.min_height_above_table_m = Some(0.002);
        assert_eq!(perceive(&rgb, Some(&depth), size, &seg, 4).unwrap().mask.count(), 1);
        assert_eq!(
            perceive(&rgb, None, size, &seg, 4).unwrap().mask.count(),
            2,
            "no depth: colour alone"
        );
    }

    fn mask(size: ImageSize, on: impl Fn(u32, u32) -> bool) -> RopeMask {
        let mut rgb = Vec::new();
        for y in 0..size.height {
            for x in 0..size.width {
                rgb.extend_from_slice(if on(x, y) { &[200, 20, 20] } else { &[40, 140, 40] });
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
    fn displacement_is_the_mean_distance_to_the_old_rope() {
        let size = ImageSize::new(40, 30);
        let before = mask(size, |_, y| y == 5);
        let after = mask(size, |_, y| y == 9);
        assert!((displacement_px(&before, &after) - 4.0).abs() < 1e-4);
        assert_eq!(displacement_px(&before, &before), 0.0);
        let diag = mask(size, |x, y| x == 0 && y == 0);
        let far = mask(size, |x, y| x == 3 && y == 4);
        assert!((displacement_px(&diag, &far) - 5.0).abs() < 1e-4);
    }

    #[test]
    fn mask_bits_are_lsb_first_and_pick_checks_the_neighbourhood() {
        let size = ImageSize::new(5, 2);
        let m = mask(size, |x, y| (x, y) == (1, 0) || (x, y) == (3, 1));
        assert_eq!(mask_bits(&m), vec![0b0000_0010, 0b0000_0001]);
        assert!(rope_near(&m, 1.5, 0.5, 0.0));
        assert!(rope_near(&m, 2.4, 0.5, 1.0));
        assert!(!rope_near(&m, 4.5, 0.5, 0.0));
    }
}
