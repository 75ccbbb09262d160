//! The area-average resize of an `rgb8` image to the model's square input. Training shards and
//! live inference both resize with [`resize_rgb`], so the model sees identically preprocessed
//! images in both.

use ropeline_schemas::ImageSize;

use crate::thumbnail::area_weights;

/// The name of the resampling [`resize_rgb`] does, recorded in every shard manifest.
pub const RESIZE_METHOD: &str = "area-average";

/// Resamples an `rgb8` image of `size` to `out_side × out_side` by area averaging (box filter):
/// each output pixel is the mean of the source area it covers, partial source pixels weighted by
/// the covered fraction, rounded to nearest. The aspect ratio is not kept: a non-square image is
/// squashed to the square, as the whole camera view is the model's input. Used for training shards
/// and for live camera images alike.
///
/// # Panics
/// If `rgb` is not `size.width * size.height * 3` bytes, or any side is zero.
pub fn resize_rgb(rgb: &[u8], size: ImageSize, out_side: u32) -> Vec<u8> {
    let (w, h, n) = (size.width as usize, size.height as usize, out_side as usize);
    assert!(
        w > 0 && h > 0 && n > 0,
        "resize_rgb: empty image {size} or output side {out_side}"
    );
    assert_eq!(rgb.len(), w * h * 3, "resize_rgb: buffer is not a {size} rgb8 image");
    if w == n && h == n {
        return rgb.to_vec();
    }
    let cols = area_weights(w, n);
    let rows = area_weights(h, n);
    // Horizontal pass: h rows of n pixels, not yet normalised (each weight set sums to w / n).
    let mut tmp = vec![0.0f64; h * n * 3];
    for y in 0..h {
        let src = &rgb[y * w * 3..(y + 1) * w * 3];
        for (ox, col) in cols.iter().enumerate() {
            let mut acc = [0.0f64; 3];
            for &(x, wx) in col {
                for c in 0..3 {
                    acc[c] += wx * f64::from(src[x * 3 + c]);
                }
            }
            tmp[(y * n + ox) * 3..(y * n + ox) * 3 + 3].copy_from_slice(&acc);
        }
    }
    let area = (w as f64 / n as f64) * (h as f64 / n as f64);
    let mut out = Vec::with_capacity(n * n * 3);
    for row in &rows {
        for ox in 0..n {
            let mut acc = [0.0f64; 3];
            for &(y, wy) in row {
                for c in 0..3 {
                    acc[c] += wy * tmp[(y * n + ox) * 3 + c];
                }
            }
            out.extend(acc.iter().map(|v| (v / area).round().clamp(0.0, 255.0) as u8));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn halving_averages_two_by_two_blocks() {
        // 4x4 image: pixel (x, y) has value 10 * (y * 4 + x) in every channel.
        let rgb: Vec<u8> = (0..16u8).flat_map(|i| [i * 10, i * 10, i * 10]).collect();
        let out = resize_rgb(&rgb, ImageSize::new(4, 4), 2);
        // Block (0,0) = pixels 0,1,4,5 → mean 25.
        let expect = [25u8, 45, 105, 125];
        for (i, e) in expect.iter().enumerate() {
            assert_eq!(&out[i * 3..i * 3 + 3], &[*e, *e, *e], "pixel {i}");
        }
    }

    #[test]
    fn fractional_cover_weights_partial_pixels() {
        // 3 pixels wide → 2: cell 0 covers pixel 0 fully and half of pixel 1.
        let rgb: Vec<u8> = [0u8, 90, 180].iter().flat_map(|&v| [v, v, v]).collect();
        let out = resize_rgb(&rgb, ImageSize::new(3, 1), 2);
        // 2x2 output: rows are identical since the source has one row (upscaled vertically).
        assert_eq!(out.len(), 12);
        assert_eq!(out[0], 30); // (0 * 1 + 90 * 0.5) / 1.5
        assert_eq!(out[3], 150); // (90 * 0.5 + 180) / 1.5
        assert_eq!(&out[..6], &out[6..]);
    }
}
