//! The paper's 32×32 RGB thumbnail for the nearest-neighbour baseline: area-averaged (each output
//! pixel is the mean of the source area it covers, with fractional weights at the borders),
//! `u8`, row-major, [`THUMBNAIL_BYTES`] bytes.

use ropeline_schemas::ImageSize;
use ropeline_schemas::tables::{THUMBNAIL_BYTES, THUMBNAIL_SIDE};

use crate::segment::VisionError;

/// The 32×32 thumbnail of an `rgb8` image of `size`.
pub fn thumbnail(rgb: &[u8], size: ImageSize) -> Result<Vec<u8>, VisionError> {
    let want = size.pixel_count() as usize * 3;
    if rgb.len() != want || size.width == 0 || size.height == 0 {
        return Err(VisionError::BadBuffer {
            what: "rgb8",
            size,
            got: rgb.len(),
            want,
        });
    }
    let cols = area_weights(size.width as usize, THUMBNAIL_SIDE);
    let rows = area_weights(size.height as usize, THUMBNAIL_SIDE);
    let w = size.width as usize;
    let mut out = Vec::with_capacity(THUMBNAIL_BYTES);
    for row in &rows {
        for col in &cols {
            let mut acc = [0.0f64; 3];
            let mut total = 0.0f64;
            for &(y, wy) in row {
                for &(x, wx) in col {
                    let i = (y * w + x) * 3;
                    let wgt = wy * wx;
                    for c in 0..3 {
                        acc[c] += wgt * f64::from(rgb[i + c]);
                    }
                    total += wgt;
                }
            }
            out.extend(acc.iter().map(|v| (v / total).round().clamp(0.0, 255.0) as u8));
        }
    }
    Ok(out)
}

/// Area-averaging weights along one axis: for each of `n` output cells, the source indices it
/// covers and the covered length of each, in source pixels (one cell's lengths sum to `src / n`).
/// The thumbnail and the training shards' resize ([`crate::resize_rgb`]) both sample with it.
pub fn area_weights(src: usize, n: usize) -> Vec<Vec<(usize, f64)>> {
    let scale = src as f64 / n as f64;
    (0..n)
        .map(|o| {
            let (a, b) = (o as f64 * scale, (o + 1) as f64 * scale);
            let first = a.floor() as usize;
            let last = (b.ceil() as usize).min(src).max(first + 1);
            (first..last)
                .map(|s| (s, ((s + 1) as f64).min(b) - (s as f64).max(a)))
                .filter(|&(_, w)| w > 0.0)
                .collect()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uniform_images_stay_uniform_at_any_size() {
        for (w, h) in [(32, 32), (96, 96), (120, 90), (7, 5), (640, 480)] {
            let rgb: Vec<u8> = (0..w * h).flat_map(|_| [10u8, 200, 30]).collect();
            let t = thumbnail(&rgb, ImageSize::new(w, h)).unwrap();
            assert_eq!(t.len(), THUMBNAIL_BYTES);
            assert!(t.chunks(3).all(|p| p == [10, 200, 30]), "{w}x{h}");
        }
    }

    #[test]
    fn area_average_of_a_64_pixel_image() {
        // 64x64: each output pixel is the mean of a 2x2 block.
        let size = ImageSize::new(64, 64);
        let rgb: Vec<u8> = (0..64 * 64)
            .flat_map(|i| if (i % 64) % 2 == 0 { [0u8, 0, 0] } else { [200, 100, 50] })
            .collect();
        let t = thumbnail(&rgb, size).unwrap();
        assert!(t.chunks(3).all(|p| p == [100, 50, 25]));
        assert!(thumbnail(&rgb[..10], size).is_err());
    }
}
