//! Frame decoding (`rgb8`, `png`, `jpeg` → `rgb8`) and the area-average resize to the model's
//! input size. Training shards and live inference use these same two functions, so the model sees
//! identically preprocessed images in both.

use ropeline_schemas::ImageSize;
use ropeline_vision::area_weights;

use crate::error::{Result, ShardError};

/// The name of the resampling [`resize_rgb`] does, recorded in every shard manifest.
pub const RESIZE_METHOD: &str = "area-average";

/// Decodes a stored frame to `rgb8` (row-major, `width * height * 3` bytes). `encoding` is the
/// frames table's `encoding` column: `rgb8`, `png` or `jpeg`. A decoded image whose size is not
/// `width × height` is an error, as is any other encoding.
pub fn decode_frame(encoding: &str, width: u32, height: u32, bytes: &[u8]) -> Result<Vec<u8>> {
    let err = |reason: String| ShardError::Decode {
        encoding: encoding.into(),
        reason,
    };
    let want = width as usize * height as usize * 3;
    if width == 0 || height == 0 {
        return Err(err(format!("the frame claims an empty size {width}x{height}")));
    }
    let (w, h, rgb) = match encoding {
        "rgb8" => (width, height, bytes.to_vec()),
        "png" => decode_png(bytes).map_err(err)?,
        "jpeg" => decode_jpeg(bytes).map_err(err)?,
        other => return Err(err(format!("unknown encoding {other:?}; expected rgb8, png or jpeg"))),
    };
    if (w, h) != (width, height) {
        return Err(err(format!(
            "the image is {w}x{h} but the frame row says {width}x{height}"
        )));
    }
    if rgb.len() != want {
        return Err(err(format!(
            "{} bytes of pixels for a {width}x{height} rgb8 image, expected {want}",
            rgb.len()
        )));
    }
    Ok(rgb)
}

/// Encodes a `width × height` `rgb8` image as PNG bytes, or says why not (a buffer of the wrong
/// length, say). The one PNG encoder of the workspace, beside the decoder.
pub fn encode_png(width: u32, height: u32, rgb: &[u8]) -> std::result::Result<Vec<u8>, String> {
    let want = width as usize * height as usize * 3;
    if rgb.len() != want {
        return Err(format!(
            "image has {} bytes, a {width}×{height} rgb8 image needs {want}",
            rgb.len()
        ));
    }
    let mut out = Vec::new();
    let mut encoder = png::Encoder::new(&mut out, width, height);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header().map_err(|e| e.to_string())?;
    writer.write_image_data(rgb).map_err(|e| e.to_string())?;
    writer.finish().map_err(|e| e.to_string())?;
    Ok(out)
}

/// Decodes PNG bytes of any colour type to `rgb8`: `(width, height, pixels)`, or why not.
pub fn decode_png(bytes: &[u8]) -> std::result::Result<(u32, u32, Vec<u8>), String> {
    let mut decoder = png::Decoder::new(std::io::Cursor::new(bytes));
    decoder.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = decoder.read_info().map_err(|e| e.to_string())?;
    let size = reader.output_buffer_size().ok_or("PNG too large")?;
    let mut buf = vec![0; size];
    let info = reader.next_frame(&mut buf).map_err(|e| e.to_string())?;
    let px = &buf[..info.buffer_size()];
    let rgb: Vec<u8> = match info.color_type {
        png::ColorType::Rgb => px.to_vec(),
        png::ColorType::Rgba => px.chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]).collect(),
        png::ColorType::Grayscale => px.iter().flat_map(|&g| [g, g, g]).collect(),
        png::ColorType::GrayscaleAlpha => px.chunks_exact(2).flat_map(|p| [p[0], p[0], p[0]]).collect(),
        png::ColorType::Indexed => return Err("indexed PNG was not expanded".into()),
    };
    Ok((info.width, info.height, rgb))
}

/// Decodes JPEG bytes (colour or grey) to `rgb8`: `(width, height, pixels)`, or why not.
pub fn decode_jpeg(bytes: &[u8]) -> std::result::Result<(u32, u32, Vec<u8>), String> {
    let mut decoder = zune_jpeg::JpegDecoder::new(std::io::Cursor::new(bytes));
    let px = decoder.decode().map_err(|e| format!("{e:?}"))?;
    let (w, h) = decoder.dimensions().ok_or("no image dimensions after decoding")?;
    let n = w * h;
    let rgb = if px.len() == n * 3 {
        px
    } else if px.len() == n {
        px.iter().flat_map(|&g| [g, g, g]).collect()
    } else if px.len() == n * 4 {
        px.chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]).collect()
    } else {
        return Err(format!("{} bytes of pixels for a {w}x{h} image", px.len()));
    };
    Ok((w as u32, h as u32, rgb))
}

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

    #[test]
    fn rgb8_decoding_checks_the_size() {
        assert!(decode_frame("rgb8", 2, 2, &[0; 12]).is_ok());
        assert!(decode_frame("rgb8", 2, 2, &[0; 11]).is_err());
        assert!(decode_frame("bmp", 2, 2, &[0; 12]).is_err());
        assert!(decode_frame("png", 2, 2, b"not a png").is_err());
        assert!(decode_frame("jpeg", 2, 2, b"not a jpeg").is_err());
    }
}
