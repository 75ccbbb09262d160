//! Camera images of a recording into the store's layouts: colour as packed `rgb8`, depth as
//! packed little-endian `32FC1` metres (NaN where the camera had no return). Rows may be padded
//! (`step` over width × pixel size); every size is checked against the bytes that hold it, so the
//! output is never larger than a small multiple of the message.

use ropeline_schemas::ImageSize;

use super::msgs::{CompressedImageMsg, ImageMsg};

/// Colour encodings ingest reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ColourEncoding {
    Rgb8,
    Bgr8,
    Rgba8,
    Bgra8,
}

impl ColourEncoding {
    pub fn from_ros(name: &str) -> Option<Self> {
        Some(match name {
            "rgb8" => Self::Rgb8,
            "bgr8" => Self::Bgr8,
            "rgba8" => Self::Rgba8,
            "bgra8" => Self::Bgra8,
            _ => return None,
        })
    }

    pub fn ros_name(self) -> &'static str {
        match self {
            Self::Rgb8 => "rgb8",
            Self::Bgr8 => "bgr8",
            Self::Rgba8 => "rgba8",
            Self::Bgra8 => "bgra8",
        }
    }

    pub fn bytes_per_pixel(self) -> u32 {
        match self {
            Self::Rgb8 | Self::Bgr8 => 3,
            Self::Rgba8 | Self::Bgra8 => 4,
        }
    }

    /// Where red, green and blue sit in a pixel.
    fn rgb_at(self) -> [usize; 3] {
        match self {
            Self::Rgb8 | Self::Rgba8 => [0, 1, 2],
            Self::Bgr8 | Self::Bgra8 => [2, 1, 0],
        }
    }
}

/// Depth encodings ingest reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DepthEncoding {
    /// `16UC1`: unsigned millimetres, 0 where the camera had no return.
    Millimetres16,
    /// `32FC1`: metres.
    Metres32,
}

impl DepthEncoding {
    pub fn from_ros(name: &str) -> Option<Self> {
        match name {
            "16UC1" | "mono16" => Some(Self::Millimetres16),
            "32FC1" => Some(Self::Metres32),
            _ => None,
        }
    }

    pub fn bytes_per_pixel(self) -> u32 {
        match self {
            Self::Millimetres16 => 2,
            Self::Metres32 => 4,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ImageError {
    #[error(
        "colour encoding {0:?} is not one ingest reads (rgb8, bgr8, rgba8, bgra8): set the camera driver's colour format to rgb8, or point [ingest.ros2] rgb_topic at a colour topic"
    )]
    UnknownColour(String),
    #[error(
        "depth encoding {0:?} is not one ingest reads (16UC1 millimetres, 32FC1 metres): point [ingest.ros2] depth_topic at the depth image aligned to the colour camera, or set it to \"\""
    )]
    UnknownDepth(String),
    #[error(
        "a {width}x{height} {encoding} image needs rows of at least {row} bytes and {need} bytes of data; it has step {step} and {got} bytes"
    )]
    Layout {
        width: u32,
        height: u32,
        encoding: String,
        row: u64,
        step: u32,
        need: u64,
        got: usize,
    },
    #[error(
        "compressed image (format {format:?}) does not decode as JPEG or PNG: {why}; point [ingest.ros2] rgb_topic at the raw image or its jpeg/png transport"
    )]
    Compressed { format: String, why: String },
    #[error("image is empty ({width}x{height})")]
    Empty { width: u32, height: u32 },
}

fn rows<'a>(msg: &ImageMsg<'a>, bpp: u32) -> Result<(ImageSize, impl Iterator<Item = &'a [u8]>), ImageError> {
    let (w, h) = (msg.width, msg.height);
    if w == 0 || h == 0 {
        return Err(ImageError::Empty { width: w, height: h });
    }
    let row = u64::from(w) * u64::from(bpp);
    let need = u64::from(msg.step) * u64::from(h);
    if u64::from(msg.step) < row || msg.data.len() as u64 != need {
        return Err(ImageError::Layout {
            width: w,
            height: h,
            encoding: msg.encoding.to_string(),
            row,
            step: msg.step,
            need,
            got: msg.data.len(),
        });
    }
    let (step, row) = (msg.step as usize, row as usize);
    let data = msg.data;
    Ok((
        ImageSize::new(w, h),
        (0..h as usize).map(move |y| &data[y * step..y * step + row]),
    ))
}

/// A colour image as packed `rgb8`.
pub fn to_rgb8(msg: &ImageMsg<'_>) -> Result<(ImageSize, Vec<u8>), ImageError> {
    let enc = ColourEncoding::from_ros(msg.encoding).ok_or_else(|| ImageError::UnknownColour(msg.encoding.into()))?;
    let bpp = enc.bytes_per_pixel() as usize;
    let (size, rows) = rows(msg, enc.bytes_per_pixel())?;
    let mut out = Vec::with_capacity(size.pixel_count() as usize * 3);
    let [r, g, b] = enc.rgb_at();
    for row in rows {
        if enc == ColourEncoding::Rgb8 {
            out.extend_from_slice(row);
        } else {
            for px in row.chunks_exact(bpp) {
                out.extend_from_slice(&[px[r], px[g], px[b]]);
            }
        }
    }
    Ok((size, out))
}

/// A `sensor_msgs/msg/CompressedImage` (JPEG or PNG, told apart by their signatures) as packed
/// `rgb8`.
pub fn compressed_to_rgb8(msg: &CompressedImageMsg<'_>) -> Result<(ImageSize, Vec<u8>), ImageError> {
    ropeline_vision::decode_image(msg.data).map_err(|e| ImageError::Compressed {
        format: msg.format.to_string(),
        why: e.to_string(),
    })
}

/// A depth image as packed little-endian `f32` metres, NaN where there was no return.
pub fn to_depth_m(msg: &ImageMsg<'_>) -> Result<(ImageSize, Vec<u8>), ImageError> {
    let enc = DepthEncoding::from_ros(msg.encoding).ok_or_else(|| ImageError::UnknownDepth(msg.encoding.into()))?;
    let (size, rows) = rows(msg, enc.bytes_per_pixel())?;
    let mut out = Vec::with_capacity(size.pixel_count() as usize * 4);
    let big = msg.is_bigendian;
    for row in rows {
        match enc {
            DepthEncoding::Millimetres16 => {
                for px in row.chunks_exact(2) {
                    let mm = if big {
                        u16::from_be_bytes([px[0], px[1]])
                    } else {
                        u16::from_le_bytes([px[0], px[1]])
                    };
                    let m = if mm == 0 { f32::NAN } else { f32::from(mm) / 1000.0 };
                    out.extend_from_slice(&m.to_le_bytes());
                }
            }
            DepthEncoding::Metres32 => {
                for px in row.chunks_exact(4) {
                    let b = [px[0], px[1], px[2], px[3]];
                    let m = if big {
                        f32::from_be_bytes(b)
                    } else {
                        f32::from_le_bytes(b)
                    };
                    let m = if m > 0.0 && m.is_finite() { m } else { f32::NAN };
                    out.extend_from_slice(&m.to_le_bytes());
                }
            }
        }
    }
    Ok((size, out))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn msg<'a>(encoding: &'a str, w: u32, h: u32, step: u32, data: &'a [u8]) -> ImageMsg<'a> {
        ImageMsg {
            stamp_ns: 0,
            height: h,
            width: w,
            encoding,
            is_bigendian: false,
            step,
            data,
        }
    }

    #[test]
    fn bgra_with_padded_rows_becomes_packed_rgb() {
        // 2x2 bgra8, rows padded to 12 bytes.
        let data = [
            3, 2, 1, 255, 6, 5, 4, 255, 0xEE, 0xEE, 0xEE, 0xEE, //
            9, 8, 7, 255, 12, 11, 10, 255, 0xEE, 0xEE, 0xEE, 0xEE,
        ];
        let (size, rgb) = to_rgb8(&msg("bgra8", 2, 2, 12, &data)).unwrap();
        assert_eq!(size, ImageSize::new(2, 2));
        assert_eq!(rgb, (1..=12).collect::<Vec<u8>>());
        let (_, rgb) = to_rgb8(&msg("bgr8", 1, 1, 4, &[3, 2, 1, 0])).unwrap();
        assert_eq!(rgb, vec![1, 2, 3]);
    }

    #[test]
    fn depth_16uc1_is_millimetres_with_zero_as_no_return() {
        let data: Vec<u8> = [1000u16, 0, 990, 1].iter().flat_map(|v| v.to_le_bytes()).collect();
        let (_, out) = to_depth_m(&msg("16UC1", 2, 2, 4, &data)).unwrap();
        let m: Vec<f32> = out
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
            .collect();
        assert_eq!(m[0], 1.0);
        assert!(m[1].is_nan());
        assert_eq!(m[2], 0.99);
        assert_eq!(m[3], 0.001);
    }

    #[test]
    fn bad_layouts_and_encodings_are_errors() {
        assert!(matches!(
            to_rgb8(&msg("rgb8", 2, 2, 5, &[0; 10])),
            Err(ImageError::Layout { .. })
        ));
        assert!(matches!(
            to_rgb8(&msg("rgb8", 2, 2, 6, &[0; 11])),
            Err(ImageError::Layout { .. })
        ));
        let e = to_rgb8(&msg("yuv422", 2, 2, 4, &[0; 8])).unwrap_err();
        assert!(e.to_string().contains("rgb_topic"), "{e}");
        assert!(matches!(
            to_depth_m(&msg("8UC1", 1, 1, 1, &[0])),
            Err(ImageError::UnknownDepth(_))
        ));
    }
}
