//! Camera frames as ROS 2 `sensor_msgs/msg/Image` in little-endian CDR, the CDR reader and writer
//! under them, and the [`FrameHeader`] attachment of every camera sample.

use serde::{Deserialize, Serialize};

use super::error::BusCodecError;
use crate::geometry::ImageSize;

// ---------------------------------------------------------------------------------------------
// Camera frames: ROS 2 sensor_msgs/msg/Image in little-endian CDR.
// ---------------------------------------------------------------------------------------------

/// MCAP schema name of camera frames.
pub const IMAGE_SCHEMA_NAME: &str = "sensor_msgs/msg/Image";
/// MCAP schema encoding of camera frames.
pub const IMAGE_SCHEMA_ENCODING: &str = "ros2msg";
/// MCAP message encoding of camera frames.
pub const IMAGE_MESSAGE_ENCODING: &str = "cdr";
/// The ROS 2 message definition of `sensor_msgs/msg/Image`, with its dependencies, as MCAP's
/// `ros2msg` schema encoding expects.
pub const IMAGE_SCHEMA_TEXT: &str = "\
std_msgs/Header header
uint32 height
uint32 width
string encoding
uint8 is_bigendian
uint32 step
uint8[] data
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
";
/// `header.frame_id` of ropeline's camera images: the camera's optical frame.
pub const CAMERA_FRAME_ID: &str = "camera";

/// Pixel formats on the bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum PixelEncoding {
    /// 3 bytes per pixel, red, green, blue, row-major from the top-left.
    Rgb8,
    /// One little-endian `f32` per pixel: metres from the camera along its axis.
    Depth32F,
}

impl PixelEncoding {
    /// The ROS 2 encoding string.
    pub fn ros_name(self) -> &'static str {
        match self {
            PixelEncoding::Rgb8 => "rgb8",
            PixelEncoding::Depth32F => "32FC1",
        }
    }

    pub fn bytes_per_pixel(self) -> u32 {
        match self {
            PixelEncoding::Rgb8 => 3,
            PixelEncoding::Depth32F => 4,
        }
    }

    pub fn from_ros_name(name: &str) -> Result<Self, BusCodecError> {
        match name {
            "rgb8" => Ok(PixelEncoding::Rgb8),
            "32FC1" => Ok(PixelEncoding::Depth32F),
            other => Err(BusCodecError::BadPixelEncoding(other.to_owned())),
        }
    }
}

/// One camera image: an RGB or a depth image of one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraImage {
    /// Robot time of the exposure, ns.
    pub stamp_ns: i64,
    pub size: ImageSize,
    pub encoding: PixelEncoding,
    /// Row-major pixels, `width * bytes_per_pixel` bytes per row, no padding.
    pub data: Vec<u8>,
}

impl CameraImage {
    pub fn rgb(stamp_ns: i64, size: ImageSize, rgb: Vec<u8>) -> Self {
        Self {
            stamp_ns,
            size,
            encoding: PixelEncoding::Rgb8,
            data: rgb,
        }
    }

    pub fn depth(stamp_ns: i64, size: ImageSize, depth_m: &[f32]) -> Self {
        let mut data = vec![0; depth_m.len() * 4];
        for (bytes, d) in data.chunks_exact_mut(4).zip(depth_m) {
            bytes.copy_from_slice(&d.to_le_bytes());
        }
        Self {
            stamp_ns,
            size,
            encoding: PixelEncoding::Depth32F,
            data,
        }
    }

    /// Bytes per row.
    pub fn step(&self) -> u32 {
        self.size.width * self.encoding.bytes_per_pixel()
    }

    /// Depth values in metres, if this is a depth image.
    pub fn depth_m(&self) -> Option<Vec<f32>> {
        (self.encoding == PixelEncoding::Depth32F).then(|| {
            self.data
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect()
        })
    }

    /// Encodes as a ROS 2 `sensor_msgs/msg/Image` in little-endian CDR.
    pub fn to_cdr(&self) -> Vec<u8> {
        let mut w = CdrWriter::with_capacity(self.data.len() + 64);
        let (sec, nanosec) = split_stamp(self.stamp_ns);
        w.i32(sec);
        w.u32(nanosec);
        w.string(CAMERA_FRAME_ID);
        w.u32(self.size.height);
        w.u32(self.size.width);
        w.string(self.encoding.ros_name());
        w.u8(0);
        w.u32(self.step());
        w.bytes(&self.data);
        w.finish()
    }

    /// Bytes of an encoded image up to the end of its stamp, the part [`Self::restamp_cdr`] rewrites.
    pub const CDR_STAMP_END: usize = 12;

    /// Rewrites the stamp of an encoded image in place (it sits at a fixed offset), so a frame shown
    /// at several instants is encoded once. A buffer shorter than [`Self::CDR_STAMP_END`] is left as is.
    pub fn restamp_cdr(cdr: &mut [u8], stamp_ns: i64) {
        let (sec, nanosec) = split_stamp(stamp_ns);
        if let Some(stamp) = cdr.get_mut(4..Self::CDR_STAMP_END) {
            stamp[..4].copy_from_slice(&sec.to_le_bytes());
            stamp[4..].copy_from_slice(&nanosec.to_le_bytes());
        }
    }

    /// Decodes a ROS 2 `sensor_msgs/msg/Image` in little-endian CDR, checking its layout.
    pub fn from_cdr(buf: &[u8]) -> Result<Self, BusCodecError> {
        let image = CameraImageRef::from_cdr(buf)?;
        Ok(Self {
            stamp_ns: image.stamp_ns,
            size: image.size,
            encoding: image.encoding,
            data: image.data.to_vec(),
        })
    }
}

/// A camera image decoded in place: its pixels borrowed from the CDR bytes, so a reader that
/// keeps few of the frames it reads copies only those.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CameraImageRef<'a> {
    pub stamp_ns: i64,
    pub size: ImageSize,
    pub encoding: PixelEncoding,
    /// Row-major pixels, [`CameraImage::data`]'s layout.
    pub data: &'a [u8],
}

impl<'a> CameraImageRef<'a> {
    /// Decodes a ROS 2 `sensor_msgs/msg/Image` in little-endian CDR, checking its layout, as
    /// [`CameraImage::from_cdr`] does.
    pub fn from_cdr(buf: &'a [u8]) -> Result<Self, BusCodecError> {
        let mut r = CdrReader::new(buf)?;
        let sec = r.i32()?;
        let nanosec = r.u32()?;
        let _frame_id = r.string()?;
        let height = r.u32()?;
        let width = r.u32()?;
        let encoding_name = r.string()?;
        let is_bigendian = r.u8()?;
        let step = r.u32()?;
        let data = r.bytes()?;
        let encoding = PixelEncoding::from_ros_name(&encoding_name)?;
        if is_bigendian != 0 {
            return Err(BusCodecError::BigEndian);
        }
        let stamp_ns = join_stamp(sec, nanosec)?;
        let size = ImageSize::new(width, height);
        let row = u64::from(width) * u64::from(encoding.bytes_per_pixel());
        if u64::from(step) != row || data.len() as u64 != row * u64::from(height) {
            return Err(BusCodecError::BadLayout {
                width,
                height,
                encoding: encoding_name,
                step,
                data_len: data.len(),
            });
        }
        Ok(Self {
            stamp_ns,
            size,
            encoding,
            data,
        })
    }
}

/// The `header.stamp` of an encoded `sensor_msgs/msg/Image` (or of any message that starts with
/// a `std_msgs/Header`), ns, without decoding the rest.
pub fn header_stamp_ns(buf: &[u8]) -> Result<i64, BusCodecError> {
    let mut r = CdrReader::new(buf)?;
    let sec = r.i32()?;
    let nanosec = r.u32()?;
    join_stamp(sec, nanosec)
}

pub(crate) fn split_stamp(ns: i64) -> (i32, u32) {
    let ns = ns.max(0);
    let sec = (ns / 1_000_000_000).min(i64::from(i32::MAX)) as i32;
    (sec, (ns % 1_000_000_000) as u32)
}

pub(crate) fn join_stamp(sec: i32, nanosec: u32) -> Result<i64, BusCodecError> {
    if sec < 0 || nanosec >= 1_000_000_000 {
        return Err(BusCodecError::BadStamp { sec, nanosec });
    }
    Ok(i64::from(sec) * 1_000_000_000 + i64::from(nanosec))
}

/// Little-endian CDR (XCDR1) writer: primitives aligned to their size, relative to the byte after
/// the 4-byte encapsulation header.
pub(crate) struct CdrWriter {
    buf: Vec<u8>,
}

const CDR_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

impl CdrWriter {
    pub(crate) fn with_capacity(n: usize) -> Self {
        let mut buf = Vec::with_capacity(n);
        buf.extend_from_slice(&CDR_HEADER);
        Self { buf }
    }
    fn align(&mut self, n: usize) {
        while !(self.buf.len() - 4).is_multiple_of(n) {
            self.buf.push(0);
        }
    }
    pub(crate) fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }
    pub(crate) fn bool(&mut self, v: bool) {
        self.buf.push(u8::from(v));
    }
    pub(crate) fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub(crate) fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub(crate) fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// A `float64[N]`: no length prefix.
    pub(crate) fn f64_array(&mut self, values: &[f64]) {
        for &v in values {
            self.f64(v);
        }
    }
    /// A `float64[]`: its length, then the values.
    pub(crate) fn f64_sequence(&mut self, values: &[f64]) {
        self.u32(values.len() as u32);
        self.f64_array(values);
    }
    pub(crate) fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }
    pub(crate) fn bytes(&mut self, b: &[u8]) {
        self.u32(b.len() as u32);
        self.buf.extend_from_slice(b);
    }
    pub(crate) fn finish(self) -> Vec<u8> {
        self.buf
    }
}

pub(crate) struct CdrReader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> CdrReader<'a> {
    pub(crate) fn new(buf: &'a [u8]) -> Result<Self, BusCodecError> {
        if buf.len() < 4 {
            return Err(BusCodecError::Truncated {
                offset: 0,
                needed: 4,
                len: buf.len(),
            });
        }
        if buf[0..2] != CDR_HEADER[0..2] {
            return Err(BusCodecError::BadEncapsulation([buf[0], buf[1]]));
        }
        Ok(Self { buf, pos: 4 })
    }
    fn take(&mut self, n: usize) -> Result<&'a [u8], BusCodecError> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.buf.len());
        let end = end.ok_or(BusCodecError::Truncated {
            offset: self.pos,
            needed: n,
            len: self.buf.len(),
        })?;
        let s = &self.buf[self.pos..end];
        self.pos = end;
        Ok(s)
    }
    fn align(&mut self, n: usize) -> Result<(), BusCodecError> {
        let pad = (n - (self.pos - 4) % n) % n;
        self.take(pad).map(|_| ())
    }
    pub(crate) fn u8(&mut self) -> Result<u8, BusCodecError> {
        Ok(self.take(1)?[0])
    }
    pub(crate) fn u32(&mut self) -> Result<u32, BusCodecError> {
        self.align(4)?;
        let b = self.take(4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    pub(crate) fn i32(&mut self) -> Result<i32, BusCodecError> {
        Ok(self.u32()? as i32)
    }
    pub(crate) fn string(&mut self) -> Result<String, BusCodecError> {
        let at = self.pos;
        let len = self.u32()? as usize;
        let raw = self.take(len)?;
        match raw.split_last() {
            Some((0, text)) => std::str::from_utf8(text)
                .map(str::to_owned)
                .map_err(|_| BusCodecError::BadString(at)),
            _ => Err(BusCodecError::BadString(at)),
        }
    }
    pub(crate) fn bytes(&mut self) -> Result<&'a [u8], BusCodecError> {
        let len = self.u32()? as usize;
        self.take(len)
    }
    pub(crate) fn bool(&mut self) -> Result<bool, BusCodecError> {
        Ok(self.u8()? != 0)
    }
    pub(crate) fn f64(&mut self) -> Result<f64, BusCodecError> {
        self.align(8)?;
        let b = self.take(8)?;
        Ok(f64::from_le_bytes(b.try_into().unwrap_or_default()))
    }
    /// A `float64[N]`.
    pub(crate) fn f64_array<const N: usize>(&mut self) -> Result<[f64; N], BusCodecError> {
        let mut out = [0.0; N];
        for v in &mut out {
            *v = self.f64()?;
        }
        Ok(out)
    }
    /// A `float64[]` (its length is checked against the bytes left before anything is allocated).
    pub(crate) fn f64_sequence(&mut self) -> Result<Vec<f64>, BusCodecError> {
        let at = self.pos;
        let len = self.u32()? as usize;
        if len.saturating_mul(8) > self.buf.len() - self.pos {
            return Err(BusCodecError::Truncated {
                offset: at,
                needed: len.saturating_mul(8),
                len: self.buf.len(),
            });
        }
        (0..len).map(|_| self.f64()).collect()
    }
}

/// Length of an encoded [`FrameHeader`].
pub const FRAME_HEADER_LEN: usize = 16;

/// The Zenoh attachment of every camera sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct FrameHeader {
    /// The frame id: a sequence number counting frames since the node started, from 0 (MCAP logs
    /// store it as the message's `sequence`, truncated to 32 bits).
    pub frame_id: u64,
    /// Robot time of the frame, ns (equal to the image's stamp).
    pub stamp_ns: i64,
}

impl FrameHeader {
    /// `frame_id` then `stamp_ns`, both little-endian.
    pub fn encode(&self) -> [u8; FRAME_HEADER_LEN] {
        let mut out = [0u8; FRAME_HEADER_LEN];
        out[..8].copy_from_slice(&self.frame_id.to_le_bytes());
        out[8..].copy_from_slice(&self.stamp_ns.to_le_bytes());
        out
    }

    pub fn decode(buf: &[u8]) -> Result<Self, BusCodecError> {
        let arr: [u8; FRAME_HEADER_LEN] = buf.try_into().map_err(|_| BusCodecError::BadFrameHeader(buf.len()))?;
        let (id, stamp) = arr.split_at(8);
        Ok(Self {
            frame_id: u64::from_le_bytes(id.try_into().unwrap_or_default()),
            stamp_ns: i64::from_le_bytes(stamp.try_into().unwrap_or_default()),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rgb() -> CameraImage {
        CameraImage::rgb(12_345_678_901, ImageSize::new(3, 2), (0..18).collect())
    }

    #[test]
    fn images_round_trip_through_cdr() {
        let img = rgb();
        let cdr = img.to_cdr();
        assert_eq!(&cdr[..4], &[0, 1, 0, 0]);
        assert_eq!(CameraImage::from_cdr(&cdr).unwrap(), img);
        let d = CameraImage::depth(5, ImageSize::new(2, 2), &[0.5, 1.0, 1.5, f32::INFINITY]);
        let back = CameraImage::from_cdr(&d.to_cdr()).unwrap();
        assert_eq!(back.depth_m().unwrap(), vec![0.5, 1.0, 1.5, f32::INFINITY]);
        let mut cdr = img.to_cdr();
        CameraImage::restamp_cdr(&mut cdr, 77_000_000_123);
        assert_eq!(
            CameraImage::from_cdr(&cdr).unwrap(),
            CameraImage {
                stamp_ns: 77_000_000_123,
                ..img
            }
        );
    }

    #[test]
    fn an_image_decoded_in_place_borrows_its_pixels_from_the_cdr() {
        let img = rgb();
        let cdr = img.to_cdr();
        let view = CameraImageRef::from_cdr(&cdr).unwrap();
        assert_eq!(
            (view.stamp_ns, view.size, view.encoding),
            (img.stamp_ns, img.size, img.encoding)
        );
        assert_eq!(view.data, &img.data[..]);
        let bytes = cdr.as_ptr_range();
        let pixels = view.data.as_ptr_range();
        assert!(
            bytes.start <= pixels.start && pixels.end <= bytes.end,
            "pixels are a slice of the CDR bytes"
        );
        let mut short = cdr.clone();
        short.truncate(cdr.len() - 1);
        assert!(
            CameraImageRef::from_cdr(&short).is_err(),
            "a truncated image is rejected in place too"
        );
    }

    #[test]
    fn cdr_layout_matches_ros2() {
        // header(4) sec(4) nanosec(4) frame_id len(4) "camera\0"(7) pad(1) height width ...
        let cdr = rgb().to_cdr();
        assert_eq!(u32::from_le_bytes(cdr[4..8].try_into().unwrap()), 12);
        assert_eq!(u32::from_le_bytes(cdr[8..12].try_into().unwrap()), 345_678_901);
        assert_eq!(u32::from_le_bytes(cdr[12..16].try_into().unwrap()), 7);
        assert_eq!(&cdr[16..23], b"camera\0");
        assert_eq!(u32::from_le_bytes(cdr[24..28].try_into().unwrap()), 2); // height, aligned
        assert_eq!(u32::from_le_bytes(cdr[28..32].try_into().unwrap()), 3); // width
    }

    #[test]
    fn malformed_images_are_errors_not_panics() {
        let cdr = rgb().to_cdr();
        for cut in 0..cdr.len() {
            assert!(CameraImage::from_cdr(&cdr[..cut]).is_err(), "truncated at {cut}");
        }
        let mut bad = cdr.clone();
        bad[1] = 0; // big-endian encapsulation
        assert!(matches!(
            CameraImage::from_cdr(&bad),
            Err(BusCodecError::BadEncapsulation(_))
        ));
        let mut bad = cdr.clone();
        bad[24] = 9; // height no longer matches the data
        assert!(matches!(
            CameraImage::from_cdr(&bad),
            Err(BusCodecError::BadLayout { .. })
        ));
        let mut bad = cdr.clone();
        bad[12] = 0xff; // absurd string length
        assert!(CameraImage::from_cdr(&bad).is_err());
        let garbage: Vec<u8> = (0..200u32).map(|i| (i * 37 % 251) as u8).collect();
        assert!(CameraImage::from_cdr(&garbage).is_err());
        let unknown = CameraImage {
            encoding: PixelEncoding::Rgb8,
            ..rgb()
        }
        .to_cdr();
        let text = String::from_utf8_lossy(&unknown).replace("rgb8", "bgr8");
        assert!(CameraImage::from_cdr(text.as_bytes()).is_err());
    }

    #[test]
    fn frame_headers_round_trip_and_check_length() {
        let h = FrameHeader {
            frame_id: 42,
            stamp_ns: 30_000_000_000,
        };
        assert_eq!(FrameHeader::decode(&h.encode()).unwrap(), h);
        assert_eq!(FrameHeader::decode(&[1, 2, 3]), Err(BusCodecError::BadFrameHeader(3)));
    }
}
