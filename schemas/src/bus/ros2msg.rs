//! The ROS 2 messages of the bus's ROS 2 key spaces, in little-endian CDR: rmw_zenoh's
//! attachment, `std_msgs/msg/String` (carrying a JSON message), `sensor_msgs/msg/CameraInfo`, and
//! ropeline's one service type:
//!
//! ```text
//! # ropeline_interfaces/srv/JsonCall
//! string json   # the request: the ropeline JSON message the service takes
//! ---
//! bool ok       # false: `json` is a ropeline.BusError saying what was wrong
//! string json   # the result: the ropeline JSON message the service answers with
//! ```
//!
//! Every service (`execute`, `reset`, `capture`, `info`, `sim/true_state`) has this type, and the
//! JSON is exactly the message of ropeline's own key space, documented by its JSON Schema
//! ([`crate::bus::JsonMessage::JSON_SCHEMA`]): one schema per message, whichever key space
//! carries it.

use super::cdr::{CdrReader, CdrWriter, join_stamp, split_stamp};
use super::error::BusCodecError;
use crate::geometry::ImageSize;

/// Bytes of an encoded [`Ros2Attachment`].
pub const ROS2_ATTACHMENT_LEN: usize = 33;
/// Bytes of an rmw GID.
pub const GID_LEN: usize = 16;

/// rmw_zenoh's attachment of every publication, query and reply (ros2/rmw_zenoh
/// `docs/design.md`, "Publishers"; `attachment_helpers.cpp`): the sequence number and the source
/// timestamp (ns since the Unix epoch) as little-endian `int64`, then the GID as zenoh-ext
/// serializes a `std::array<uint8_t, 16>`: one length byte (16) and the 16 bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Ros2Attachment {
    pub sequence_number: i64,
    pub source_timestamp_ns: i64,
    pub gid: [u8; GID_LEN],
}

impl Ros2Attachment {
    pub fn encode(&self) -> [u8; ROS2_ATTACHMENT_LEN] {
        let mut out = [0u8; ROS2_ATTACHMENT_LEN];
        out[..8].copy_from_slice(&self.sequence_number.to_le_bytes());
        out[8..16].copy_from_slice(&self.source_timestamp_ns.to_le_bytes());
        out[16] = GID_LEN as u8;
        out[17..].copy_from_slice(&self.gid);
        out
    }

    pub fn decode(buf: &[u8]) -> Result<Self, BusCodecError> {
        let bad = || BusCodecError::BadRos2Attachment(buf.len());
        let arr: [u8; ROS2_ATTACHMENT_LEN] = buf.try_into().map_err(|_| bad())?;
        if usize::from(arr[16]) != GID_LEN {
            return Err(bad());
        }
        let word = |at: usize| {
            let mut b = [0u8; 8];
            b.copy_from_slice(&arr[at..at + 8]);
            i64::from_le_bytes(b)
        };
        let mut gid = [0u8; GID_LEN];
        gid.copy_from_slice(&arr[17..]);
        Ok(Self {
            sequence_number: word(0),
            source_timestamp_ns: word(8),
            gid,
        })
    }
}

/// A `std_msgs/msg/String` holding `text`.
pub fn string_to_cdr(text: &str) -> Vec<u8> {
    let mut w = CdrWriter::with_capacity(text.len() + 16);
    w.string(text);
    w.finish()
}

/// The text of a `std_msgs/msg/String`.
pub fn string_from_cdr(buf: &[u8]) -> Result<String, BusCodecError> {
    CdrReader::new(buf)?.string()
}

/// A `JsonCall` request carrying `json` (UTF-8, as every JSON message of the bus is).
pub fn json_call_request_to_cdr(json: &[u8]) -> Result<Vec<u8>, BusCodecError> {
    let text = std::str::from_utf8(json).map_err(|_| BusCodecError::BadString(0))?;
    Ok(string_to_cdr(text))
}

/// The JSON of a `JsonCall` request.
pub fn json_call_request_from_cdr(buf: &[u8]) -> Result<String, BusCodecError> {
    string_from_cdr(buf)
}

/// A `JsonCall` response: `Ok` the result's JSON, `Err` a `ropeline.BusError`'s.
pub fn json_call_response_to_cdr(reply: Result<&[u8], &[u8]>) -> Result<Vec<u8>, BusCodecError> {
    let (ok, json) = match reply {
        Ok(json) => (true, json),
        Err(json) => (false, json),
    };
    let text = std::str::from_utf8(json).map_err(|_| BusCodecError::BadString(0))?;
    let mut w = CdrWriter::with_capacity(text.len() + 16);
    w.bool(ok);
    w.string(text);
    Ok(w.finish())
}

/// A `JsonCall` response's JSON: `Ok` a result, `Err` an error.
pub fn json_call_response_from_cdr(buf: &[u8]) -> Result<Result<String, String>, BusCodecError> {
    let mut r = CdrReader::new(buf)?;
    let ok = r.bool()?;
    let json = r.string()?;
    Ok(if ok { Ok(json) } else { Err(json) })
}

/// `sensor_msgs/msg/CameraInfo` of a camera without distortion (`plumb_bob`, all zero).
#[derive(Debug, Clone, PartialEq)]
pub struct CameraInfo {
    pub stamp_ns: i64,
    pub size: ImageSize,
    /// Row-major 3×3 intrinsics: fx 0 cx / 0 fy cy / 0 0 1, pixels.
    pub k: [f64; 9],
}

impl CameraInfo {
    /// A pinhole camera with focal lengths `fx`, `fy` and principal point (`cx`, `cy`), pixels.
    pub fn pinhole(stamp_ns: i64, size: ImageSize, fx: f64, fy: f64, cx: f64, cy: f64) -> Self {
        Self {
            stamp_ns,
            size,
            k: [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
        }
    }

    /// The projection matrix of a monocular camera: `K` with a zero fourth column.
    fn p(&self) -> [f64; 12] {
        let k = &self.k;
        [k[0], k[1], k[2], 0.0, k[3], k[4], k[5], 0.0, k[6], k[7], k[8], 0.0]
    }

    pub fn to_cdr(&self) -> Vec<u8> {
        let mut w = CdrWriter::with_capacity(512);
        let (sec, nanosec) = split_stamp(self.stamp_ns);
        w.i32(sec);
        w.u32(nanosec);
        w.string(super::cdr::CAMERA_FRAME_ID);
        w.u32(self.size.height);
        w.u32(self.size.width);
        w.string("plumb_bob");
        w.f64_sequence(&[0.0; 5]);
        w.f64_array(&self.k);
        w.f64_array(&[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
        w.f64_array(&self.p());
        w.u32(0); // binning_x
        w.u32(0); // binning_y
        for v in [0, 0, 0, 0] {
            w.u32(v); // roi: x_offset, y_offset, height, width (all zero: the full image)
        }
        w.bool(false); // roi.do_rectify
        w.finish()
    }

    pub fn from_cdr(buf: &[u8]) -> Result<Self, BusCodecError> {
        let mut r = CdrReader::new(buf)?;
        let sec = r.i32()?;
        let nanosec = r.u32()?;
        let _frame_id = r.string()?;
        let height = r.u32()?;
        let width = r.u32()?;
        let _model = r.string()?;
        let _d = r.f64_sequence()?;
        let k = r.f64_array::<9>()?;
        let _r = r.f64_array::<9>()?;
        let _p = r.f64_array::<12>()?;
        for _ in 0..6 {
            r.u32()?; // binning and roi
        }
        r.bool()?;
        Ok(Self {
            stamp_ns: join_stamp(sec, nanosec)?,
            size: ImageSize::new(width, height),
            k,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn attachments_have_rmw_zenohs_layout() {
        let a = Ros2Attachment {
            sequence_number: 7,
            source_timestamp_ns: 1_472_688_000_000_000_001,
            gid: [0xab; GID_LEN],
        };
        let bytes = a.encode();
        // ros2/rmw_zenoh docs/design.md: 8 bytes sequence number (LE), 8 bytes timestamp (LE),
        // 1 byte GID length (16), 16 bytes GID.
        assert_eq!(bytes.len(), 33);
        assert_eq!(&bytes[..8], &7i64.to_le_bytes());
        assert_eq!(&bytes[8..16], &1_472_688_000_000_000_001i64.to_le_bytes());
        assert_eq!(bytes[16], 16);
        assert_eq!(&bytes[17..], &[0xab; 16]);
        assert_eq!(Ros2Attachment::decode(&bytes).unwrap(), a);
        assert!(Ros2Attachment::decode(&bytes[..32]).is_err());
        let mut bad = bytes;
        bad[16] = 15;
        assert_eq!(Ros2Attachment::decode(&bad), Err(BusCodecError::BadRos2Attachment(33)));
    }

    #[test]
    fn strings_and_json_calls_round_trip_in_cdr() {
        let cdr = string_to_cdr("{\"a\":1}");
        // encapsulation, length 8 (7 bytes and the NUL), the text
        assert_eq!(&cdr[..8], &[0, 1, 0, 0, 8, 0, 0, 0]);
        assert_eq!(string_from_cdr(&cdr).unwrap(), "{\"a\":1}");
        let req = json_call_request_to_cdr(b"{}").unwrap();
        assert_eq!(json_call_request_from_cdr(&req).unwrap(), "{}");
        let ok = json_call_response_to_cdr(Ok(b"{\"x\":2}")).unwrap();
        assert_eq!(json_call_response_from_cdr(&ok).unwrap(), Ok("{\"x\":2}".to_owned()));
        let err = json_call_response_to_cdr(Err(b"{\"kind\":\"busy\"}")).unwrap();
        assert_eq!(
            json_call_response_from_cdr(&err).unwrap(),
            Err("{\"kind\":\"busy\"}".to_owned())
        );
        // bool at offset 4, then the string's length aligned to 4
        assert_eq!(&ok[4..12], &[1, 0, 0, 0, 8, 0, 0, 0]);
        assert!(json_call_request_to_cdr(b"\xff").is_err());
        for cut in 0..ok.len() {
            assert!(json_call_response_from_cdr(&ok[..cut]).is_err(), "truncated at {cut}");
        }
    }

    #[test]
    fn camera_info_round_trips_and_is_laid_out_as_ros_2s() {
        let info = CameraInfo::pinhole(3_000_000_001, ImageSize::new(240, 180), 400.0, 401.0, 120.0, 90.0);
        let cdr = info.to_cdr();
        assert_eq!(CameraInfo::from_cdr(&cdr).unwrap(), info);
        // header: stamp(8) frame_id "camera"(4+7, pad 1) | height width | "plumb_bob" (4+10, pad 2)
        // | d: length 5 at 48, values from 52 (8-aligned counting from after the 4-byte
        // encapsulation header) | k from 92
        assert_eq!(u32::from_le_bytes(cdr[24..28].try_into().unwrap()), 180);
        assert_eq!(&cdr[36..46], b"plumb_bob\0");
        assert_eq!(u32::from_le_bytes(cdr[48..52].try_into().unwrap()), 5);
        assert_eq!(f64::from_le_bytes(cdr[92..100].try_into().unwrap()), 400.0);
        for cut in 0..cdr.len() {
            assert!(CameraInfo::from_cdr(&cdr[..cut]).is_err(), "truncated at {cut}");
        }
        let mut huge = cdr.clone();
        huge[48..52].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(
            CameraInfo::from_cdr(&huge).is_err(),
            "a corrupt length is refused before allocating"
        );
    }
}
