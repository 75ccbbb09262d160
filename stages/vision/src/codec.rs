//! Image codecs: PNG and JPEG bytes to `rgb8` and `rgb8` to PNG, and the store's frame encodings
//! (`rgb8`, `png`, `jpeg`). Every stage reads and writes images through these functions, so a
//! training shard, a live camera image, a goal photo and a report figure are decoded alike.
//!
//! Sizes read from an image's header are checked against [`MAX_IMAGE_PIXELS`] and
//! [`MAX_IMAGE_SIDE`] before any pixel buffer is allocated: a few bytes claiming a huge image are
//! an error, not an allocation.

use ropeline_schemas::ImageSize;

/// The most pixels a decoded image may have (64 Mi: a 48-megapixel photo fits; its `rgb8` pixels
/// take 192 MiB).
pub const MAX_IMAGE_PIXELS: u64 = 64 * 1024 * 1024;
/// The longest side a decoded image may have, pixels.
pub const MAX_IMAGE_SIDE: u32 = 16_384;

/// Why an image could not be decoded or encoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CodecError {
    #[error("not a readable PNG: {0}")]
    Png(String),
    #[error("not a readable JPEG: {0}")]
    Jpeg(String),
    #[error("neither a PNG nor a JPEG (judged by its first bytes); use an 8-bit PNG or a baseline JPEG")]
    UnknownFormat,
    #[error(
        "the image claims to be {width}x{height}, more than the {MAX_IMAGE_PIXELS} pixels (or \
         {MAX_IMAGE_SIDE} per side) ropeline decodes; scale it down"
    )]
    TooLarge { width: u64, height: u64 },
    #[error("the frame claims an empty size {0}")]
    EmptySize(ImageSize),
    #[error("unknown encoding {0:?}; expected rgb8, png or jpeg")]
    UnknownEncoding(String),
    #[error("the image is {got} but the frame row says {want}")]
    SizeMismatch { got: ImageSize, want: ImageSize },
    #[error("{got} bytes of pixels for a {size} rgb8 image, expected {want}")]
    BadLength { size: ImageSize, got: usize, want: usize },
}

/// The byte length of an `rgb8` image of `size`.
fn rgb8_len(size: ImageSize) -> usize {
    size.width as usize * size.height as usize * 3
}

/// Refuses a size read from an image header before anything is allocated for it.
fn check_dimensions(width: u64, height: u64) -> Result<(), CodecError> {
    let side = u64::from(MAX_IMAGE_SIDE);
    if width > side || height > side || width.saturating_mul(height) > MAX_IMAGE_PIXELS {
        return Err(CodecError::TooLarge { width, height });
    }
    Ok(())
}

/// Decodes a stored frame to `rgb8` (row-major, `size.width * size.height * 3` bytes). `encoding`
/// is the frames table's `encoding` column: `rgb8`, `png` or `jpeg`. A decoded image whose size
/// is not `size` is an error, as is any other encoding.
pub fn decode_frame(encoding: &str, size: ImageSize, bytes: &[u8]) -> Result<Vec<u8>, CodecError> {
    if size.width == 0 || size.height == 0 {
        return Err(CodecError::EmptySize(size));
    }
    let (got, rgb) = match encoding {
        "rgb8" => (size, bytes.to_vec()),
        "png" => decode_png(bytes)?,
        "jpeg" => decode_jpeg(bytes)?,
        other => return Err(CodecError::UnknownEncoding(other.to_owned())),
    };
    if got != size {
        return Err(CodecError::SizeMismatch { got, want: size });
    }
    let want = rgb8_len(size);
    if rgb.len() != want {
        return Err(CodecError::BadLength {
            size,
            got: rgb.len(),
            want,
        });
    }
    Ok(rgb)
}

/// Decodes PNG or JPEG bytes, told apart by their signature (not by a file name), to `rgb8`.
pub fn decode_image(bytes: &[u8]) -> Result<(ImageSize, Vec<u8>), CodecError> {
    const PNG_SIGNATURE: &[u8] = b"\x89PNG\r\n\x1a\n";
    const JPEG_SIGNATURE: &[u8] = &[0xFF, 0xD8, 0xFF];
    if bytes.starts_with(PNG_SIGNATURE) {
        decode_png(bytes)
    } else if bytes.starts_with(JPEG_SIGNATURE) {
        decode_jpeg(bytes)
    } else {
        Err(CodecError::UnknownFormat)
    }
}

/// Encodes a `size` `rgb8` image as PNG bytes, or says why not (a buffer of the wrong length).
pub fn encode_png(size: ImageSize, rgb: &[u8]) -> Result<Vec<u8>, CodecError> {
    let want = rgb8_len(size);
    if rgb.len() != want {
        return Err(CodecError::BadLength {
            size,
            got: rgb.len(),
            want,
        });
    }
    let png_err = |e: png::EncodingError| CodecError::Png(e.to_string());
    let mut out = Vec::new();
    let mut encoder = png::Encoder::new(&mut out, size.width, size.height);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header().map_err(png_err)?;
    writer.write_image_data(rgb).map_err(png_err)?;
    writer.finish().map_err(png_err)?;
    Ok(out)
}

/// Decodes PNG bytes of any colour type and depth to `rgb8` (alpha dropped, grey repeated,
/// 16-bit samples cut to their high byte).
pub fn decode_png(bytes: &[u8]) -> Result<(ImageSize, Vec<u8>), CodecError> {
    let png_err = |e: png::DecodingError| CodecError::Png(e.to_string());
    let mut decoder = png::Decoder::new(std::io::Cursor::new(bytes));
    decoder.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = decoder.read_info().map_err(png_err)?;
    let header = reader.info();
    check_dimensions(u64::from(header.width), u64::from(header.height))?;
    let len = reader
        .output_buffer_size()
        .ok_or_else(|| CodecError::Png("its size overflows this machine's addresses".into()))?;
    let mut buf = vec![0; len];
    let info = reader.next_frame(&mut buf).map_err(png_err)?;
    let px = &buf[..info.buffer_size()];
    let rgb: Vec<u8> = match info.color_type {
        png::ColorType::Rgb => px.to_vec(),
        png::ColorType::Rgba => px.chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]).collect(),
        png::ColorType::Grayscale => px.iter().flat_map(|&g| [g, g, g]).collect(),
        png::ColorType::GrayscaleAlpha => px.chunks_exact(2).flat_map(|p| [p[0], p[0], p[0]]).collect(),
        png::ColorType::Indexed => return Err(CodecError::Png("indexed PNG was not expanded".into())),
    };
    Ok((ImageSize::new(info.width, info.height), rgb))
}

/// Decodes JPEG bytes (colour or grey) to `rgb8`.
pub fn decode_jpeg(bytes: &[u8]) -> Result<(ImageSize, Vec<u8>), CodecError> {
    let jpeg_err = |e: zune_jpeg::errors::DecodeErrors| CodecError::Jpeg(format!("{e:?}"));
    let options = zune_jpeg::zune_core::options::DecoderOptions::default()
        .set_max_width(MAX_IMAGE_SIDE as usize)
        .set_max_height(MAX_IMAGE_SIDE as usize);
    let mut decoder = zune_jpeg::JpegDecoder::new_with_options(std::io::Cursor::new(bytes), options);
    decoder.decode_headers().map_err(jpeg_err)?;
    let (w, h) = decoder
        .dimensions()
        .ok_or_else(|| CodecError::Jpeg("no image dimensions in its headers".into()))?;
    check_dimensions(w as u64, h as u64)?;
    let px = decoder.decode().map_err(jpeg_err)?;
    let n = w * h;
    let rgb = if px.len() == n * 3 {
        px
    } else if px.len() == n {
        px.iter().flat_map(|&g| [g, g, g]).collect()
    } else if px.len() == n * 4 {
        px.chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]).collect()
    } else {
        return Err(CodecError::Jpeg(format!(
            "{} bytes of pixels for a {w}x{h} image",
            px.len()
        )));
    };
    // Both sides are at most MAX_IMAGE_SIDE, so they fit in u32.
    Ok((ImageSize::new(w as u32, h as u32), rgb))
}

#[cfg(test)]
mod tests {
    use super::*;

    const SOLID_JPEG: &[u8] = include_bytes!("../tests/data/solid-8x8.jpg");

    fn gradient(size: ImageSize) -> Vec<u8> {
        (0..size.pixel_count() as usize * 3)
            .map(|i| (i * 7 % 251) as u8)
            .collect()
    }

    #[test]
    fn png_round_trips_exactly() {
        let size = ImageSize::new(5, 3);
        let rgb = gradient(size);
        let bytes = encode_png(size, &rgb).unwrap();
        assert_eq!(decode_png(&bytes).unwrap(), (size, rgb.clone()));
        assert_eq!(decode_image(&bytes).unwrap(), (size, rgb));
    }

    #[test]
    fn encoding_a_short_buffer_is_refused() {
        let err = encode_png(ImageSize::new(2, 2), &[0; 11]).unwrap_err();
        assert_eq!(
            err,
            CodecError::BadLength {
                size: ImageSize::new(2, 2),
                got: 11,
                want: 12
            }
        );
    }

    #[test]
    fn jpeg_decodes_close_to_its_colour_and_is_recognised_by_its_bytes() {
        // A solid rgb(200, 40, 90) at quality 100.
        let (size, rgb) = decode_image(SOLID_JPEG).unwrap();
        assert_eq!(size, ImageSize::new(8, 8));
        assert_eq!(rgb.len(), 8 * 8 * 3);
        for px in rgb.chunks(3) {
            for (got, want) in px.iter().zip([200u8, 40, 90]) {
                assert!(got.abs_diff(want) <= 3, "jpeg pixel {px:?}");
            }
        }
        assert_eq!(decode_jpeg(SOLID_JPEG).unwrap().1, rgb);
    }

    #[test]
    fn frames_are_checked_against_their_row() {
        let size = ImageSize::new(2, 2);
        assert!(decode_frame("rgb8", size, &[0; 12]).is_ok());
        assert!(matches!(
            decode_frame("rgb8", size, &[0; 11]),
            Err(CodecError::BadLength { .. })
        ));
        assert_eq!(
            decode_frame("bmp", size, &[0; 12]),
            Err(CodecError::UnknownEncoding("bmp".into()))
        );
        assert!(matches!(
            decode_frame("png", size, b"not a png"),
            Err(CodecError::Png(_))
        ));
        assert!(matches!(
            decode_frame("jpeg", size, b"not a jpeg"),
            Err(CodecError::Jpeg(_))
        ));
        assert_eq!(
            decode_frame("rgb8", ImageSize::new(0, 2), &[]),
            Err(CodecError::EmptySize(ImageSize::new(0, 2)))
        );
        let png = encode_png(ImageSize::new(1, 4), &[9; 12]).unwrap();
        assert_eq!(
            decode_frame("png", size, &png),
            Err(CodecError::SizeMismatch {
                got: ImageSize::new(1, 4),
                want: size
            })
        );
        assert_eq!(decode_image(b"GIF89a"), Err(CodecError::UnknownFormat));
    }

    /// Rewrites the width and height of a PNG's IHDR chunk (and its CRC) to claim another size.
    fn claim_png_size(png: &[u8], width: u32, height: u32) -> Vec<u8> {
        let mut out = png.to_vec();
        // Signature (8), IHDR length (4), "IHDR" (4), then width and height.
        out[16..20].copy_from_slice(&width.to_be_bytes());
        out[20..24].copy_from_slice(&height.to_be_bytes());
        let crc = crc32(&out[12..29]);
        out[29..33].copy_from_slice(&crc.to_be_bytes());
        out
    }

    fn crc32(bytes: &[u8]) -> u32 {
        let mut crc = 0xFFFF_FFFFu32;
        for &b in bytes {
            crc ^= u32::from(b);
            for _ in 0..8 {
                crc = if crc & 1 == 1 {
                    (crc >> 1) ^ 0xEDB8_8320
                } else {
                    crc >> 1
                };
            }
        }
        !crc
    }

    #[test]
    fn a_header_claiming_a_huge_image_is_refused_before_allocating() {
        let png = encode_png(ImageSize::new(2, 2), &[1; 12]).unwrap();
        // 100 000 × 100 000 rgb8 would be 30 GB: refused from the header alone.
        let huge = claim_png_size(&png, 100_000, 100_000);
        assert_eq!(
            decode_png(&huge),
            Err(CodecError::TooLarge {
                width: 100_000,
                height: 100_000
            })
        );
        // Within each side's bound but too many pixels together.
        let wide = claim_png_size(&png, MAX_IMAGE_SIDE, MAX_IMAGE_SIDE);
        assert!(matches!(decode_png(&wide), Err(CodecError::TooLarge { .. })));
        // The header rewrite itself is sound: the original size still decodes.
        assert!(decode_png(&claim_png_size(&png, 2, 2)).is_ok());
    }

    #[test]
    fn a_jpeg_header_claiming_a_huge_image_is_refused() {
        // The SOF0 marker (FF C0) holds the height then the width, two bytes each, after its
        // length (2) and precision (1).
        let mut jpeg = SOLID_JPEG.to_vec();
        let sof = jpeg.windows(2).position(|w| w == [0xFF, 0xC0]).unwrap();
        jpeg[sof + 5..sof + 7].copy_from_slice(&60_000u16.to_be_bytes());
        jpeg[sof + 7..sof + 9].copy_from_slice(&60_000u16.to_be_bytes());
        assert!(decode_jpeg(&jpeg).is_err());
        let err = decode_jpeg(&jpeg).unwrap_err().to_string();
        assert!(err.contains("60000"), "{err}");
    }
}
