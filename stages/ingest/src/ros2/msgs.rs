//! The ROS 2 messages a recording's mapped topics carry, decoded from CDR, and their `ros2msg`
//! definitions (the top-level `.msg`, then each dependency after a line of 80 `=` and
//! `MSG: pkg/Type`, as rosbag2_storage_mcap writes them).

use super::cdr::{CdrError, CdrReader, CdrWriter};

pub const IMAGE: &str = "sensor_msgs/msg/Image";
pub const COMPRESSED_IMAGE: &str = "sensor_msgs/msg/CompressedImage";
pub const CAMERA_INFO: &str = "sensor_msgs/msg/CameraInfo";
pub const STRING: &str = "std_msgs/msg/String";
pub const POSE_ARRAY: &str = "geometry_msgs/msg/PoseArray";

const SEPARATOR: &str = "================================================================================";

const HEADER_MSG: &str = "builtin_interfaces/Time stamp\nstring frame_id\n";
const TIME_MSG: &str = "int32 sec\nuint32 nanosec\n";

fn with_deps(top: &str, deps: &[(&str, &str)]) -> String {
    let mut text = top.to_string();
    for (name, body) in deps {
        text.push_str(&format!("{SEPARATOR}\nMSG: {name}\n{body}"));
    }
    text
}

/// The `ros2msg` schema text of a message type this module knows.
pub fn definition(type_name: &str) -> Option<String> {
    let header = [("std_msgs/Header", HEADER_MSG), ("builtin_interfaces/Time", TIME_MSG)];
    Some(match type_name {
        IMAGE => with_deps(
            "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n",
            &header,
        ),
        CAMERA_INFO => with_deps(
            "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nRegionOfInterest roi\n",
            &[
                header[0],
                header[1],
                (
                    "sensor_msgs/RegionOfInterest",
                    "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n",
                ),
            ],
        ),
        COMPRESSED_IMAGE => with_deps("std_msgs/Header header\nstring format\nuint8[] data\n", &header),
        STRING => "string data\n".to_string(),
        POSE_ARRAY => with_deps(
            "std_msgs/Header header\ngeometry_msgs/Pose[] poses\n",
            &[
                header[0],
                header[1],
                ("geometry_msgs/Pose", "Point position\nQuaternion orientation\n"),
                ("geometry_msgs/Point", "float64 x\nfloat64 y\nfloat64 z\n"),
                (
                    "geometry_msgs/Quaternion",
                    "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
                ),
            ],
        ),
        _ => return None,
    })
}

/// `std_msgs/Header`'s stamp as nanoseconds (a negative or unnormalised stamp is an error).
fn stamp(r: &mut CdrReader<'_>) -> Result<i64, MsgError> {
    let sec = r.i32("header.stamp.sec")?;
    let nanosec = r.u32("header.stamp.nanosec")?;
    if sec < 0 || nanosec >= 1_000_000_000 {
        return Err(MsgError::Stamp { sec, nanosec });
    }
    r.string("header.frame_id")?;
    Ok(i64::from(sec) * 1_000_000_000 + i64::from(nanosec))
}

fn write_header(w: &mut CdrWriter, stamp_ns: i64, frame_id: &str) {
    let ns = stamp_ns.max(0);
    w.i32((ns / 1_000_000_000).min(i64::from(i32::MAX)) as i32);
    w.u32((ns % 1_000_000_000) as u32);
    w.string(frame_id);
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MsgError {
    #[error(transparent)]
    Cdr(#[from] CdrError),
    #[error("header.stamp {sec} s {nanosec} ns is not a valid time")]
    Stamp { sec: i32, nanosec: u32 },
}

/// A `sensor_msgs/msg/Image`, its pixels borrowed from the message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ImageMsg<'a> {
    pub stamp_ns: i64,
    pub height: u32,
    pub width: u32,
    pub encoding: &'a str,
    pub is_bigendian: bool,
    pub step: u32,
    pub data: &'a [u8],
}

impl<'a> ImageMsg<'a> {
    pub fn decode(buf: &'a [u8]) -> Result<Self, MsgError> {
        let mut r = CdrReader::new(buf)?;
        let stamp_ns = stamp(&mut r)?;
        Ok(Self {
            stamp_ns,
            height: r.u32("height")?,
            width: r.u32("width")?,
            encoding: r.string("encoding")?,
            is_bigendian: r.u8("is_bigendian")? != 0,
            step: r.u32("step")?,
            data: r.bytes("data")?,
        })
    }

    pub fn encode(&self, frame_id: &str) -> Vec<u8> {
        let mut w = CdrWriter::with_capacity(self.data.len() + 64);
        write_header(&mut w, self.stamp_ns, frame_id);
        w.u32(self.height);
        w.u32(self.width);
        w.string(self.encoding);
        w.u8(u8::from(self.is_bigendian));
        w.u32(self.step);
        w.bytes(self.data);
        w.finish()
    }
}

/// A `sensor_msgs/msg/CompressedImage` (`format` as image_transport writes it: `jpeg`, `png`, or
/// `rgb8; jpeg compressed bgr8`), its bytes borrowed from the message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CompressedImageMsg<'a> {
    pub stamp_ns: i64,
    pub format: &'a str,
    pub data: &'a [u8],
}

impl<'a> CompressedImageMsg<'a> {
    pub fn decode(buf: &'a [u8]) -> Result<Self, MsgError> {
        let mut r = CdrReader::new(buf)?;
        let stamp_ns = stamp(&mut r)?;
        Ok(Self {
            stamp_ns,
            format: r.string("format")?,
            data: r.bytes("data")?,
        })
    }

    pub fn encode(&self, frame_id: &str) -> Vec<u8> {
        let mut w = CdrWriter::with_capacity(self.data.len() + 64);
        write_header(&mut w, self.stamp_ns, frame_id);
        w.string(self.format);
        w.bytes(self.data);
        w.finish()
    }
}

/// What ingest keeps of a `sensor_msgs/msg/CameraInfo`: the image size and the intrinsics.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct CameraInfoMsg {
    #[serde(skip)]
    pub stamp_ns: i64,
    pub height: u32,
    pub width: u32,
    pub distortion_model: String,
    pub d: Vec<f64>,
    pub k: [f64; 9],
    pub p: [f64; 12],
}

impl CameraInfoMsg {
    pub fn decode(buf: &[u8]) -> Result<Self, MsgError> {
        let mut r = CdrReader::new(buf)?;
        let stamp_ns = stamp(&mut r)?;
        let height = r.u32("height")?;
        let width = r.u32("width")?;
        let distortion_model = r.string("distortion_model")?.to_string();
        let d = r.f64_seq("d")?;
        let k = r.f64_array::<9>("k")?;
        let _r = r.f64_array::<9>("r")?;
        let p = r.f64_array::<12>("p")?;
        Ok(Self {
            stamp_ns,
            height,
            width,
            distortion_model,
            d,
            k,
            p,
        })
    }

    pub fn encode(&self, frame_id: &str) -> Vec<u8> {
        let mut w = CdrWriter::with_capacity(512);
        write_header(&mut w, self.stamp_ns, frame_id);
        w.u32(self.height);
        w.u32(self.width);
        w.string(&self.distortion_model);
        w.f64_seq(&self.d);
        let identity = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        for v in self.k.iter().chain(&identity).chain(&self.p) {
            w.f64(*v);
        }
        for v in [1, 1, 0, 0, 0, 0] {
            w.u32(v); // binning_x, binning_y, roi x_offset, y_offset, height, width
        }
        w.u8(0); // roi.do_rectify
        w.finish()
    }
}

/// A `geometry_msgs/msg/PoseArray`: its stamp and the poses' positions (x, y, z metres); the
/// orientations are read past, not kept.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseArrayMsg {
    pub stamp_ns: i64,
    pub positions: Vec<[f64; 3]>,
}

/// Bytes of one `geometry_msgs/Pose` in CDR: seven float64.
const POSE_BYTES: usize = 7 * 8;

impl PoseArrayMsg {
    pub fn decode(buf: &[u8]) -> Result<Self, MsgError> {
        let mut r = CdrReader::new(buf)?;
        let stamp_ns = stamp(&mut r)?;
        let n = r.u32("poses")? as usize;
        // Bounded by the bytes left before anything is reserved.
        if n.saturating_mul(POSE_BYTES) > buf.len() {
            return Err(MsgError::Cdr(CdrError::Short {
                what: "poses",
                at: 0,
                need: (n as u64).saturating_mul(POSE_BYTES as u64),
                left: buf.len(),
            }));
        }
        let mut positions = Vec::with_capacity(n);
        for _ in 0..n {
            positions.push(r.f64_array::<3>("pose position")?);
            r.f64_array::<4>("pose orientation")?;
        }
        Ok(Self { stamp_ns, positions })
    }

    pub fn encode(&self, frame_id: &str) -> Vec<u8> {
        let mut w = CdrWriter::with_capacity(64 + self.positions.len() * POSE_BYTES);
        write_header(&mut w, self.stamp_ns, frame_id);
        w.u32(self.positions.len() as u32);
        for p in &self.positions {
            for v in p.iter().chain(&[0.0, 0.0, 0.0, 1.0]) {
                w.f64(*v);
            }
        }
        w.finish()
    }
}

/// A `std_msgs/msg/String`'s text.
pub fn decode_string(buf: &[u8]) -> Result<&str, MsgError> {
    Ok(CdrReader::new(buf)?.string("data")?)
}

pub fn encode_string(text: &str) -> Vec<u8> {
    let mut w = CdrWriter::with_capacity(text.len() + 8);
    w.string(text);
    w.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_image_reads_back_with_its_stamp_and_padding() {
        let data: Vec<u8> = (0..2 * 8).collect();
        let msg = ImageMsg {
            stamp_ns: 1_700_000_000_123_456_789,
            height: 2,
            width: 2,
            encoding: "rgb8",
            is_bigendian: false,
            step: 8,
            data: &data,
        };
        let cdr = msg.encode("camera_color_optical_frame");
        assert_eq!(ImageMsg::decode(&cdr).unwrap(), msg);
        // A cut message is an error naming the field, never a panic or an allocation.
        let err = ImageMsg::decode(&cdr[..cdr.len() - 3]).unwrap_err().to_string();
        assert!(err.contains("data"), "{err}");
    }

    #[test]
    fn camera_info_keeps_the_intrinsics() {
        let info = CameraInfoMsg {
            stamp_ns: 5,
            height: 480,
            width: 640,
            distortion_model: "plumb_bob".into(),
            d: vec![0.1, -0.2, 0.0, 0.0, 0.0],
            k: [615.0, 0.0, 320.0, 0.0, 615.0, 240.0, 0.0, 0.0, 1.0],
            p: [615.0, 0.0, 320.0, 0.0, 0.0, 615.0, 240.0, 0.0, 0.0, 0.0, 1.0, 0.0],
        };
        assert_eq!(CameraInfoMsg::decode(&info.encode("cam")).unwrap(), info);
    }

    #[test]
    fn pose_arrays_read_back_and_a_huge_count_is_an_error() {
        let m = PoseArrayMsg {
            stamp_ns: 42,
            positions: vec![[0.1, -0.2, 0.0], [0.15, -0.1, 0.05]],
        };
        assert_eq!(PoseArrayMsg::decode(&m.encode("table")).unwrap(), m);
        let mut cdr = PoseArrayMsg {
            stamp_ns: 1,
            positions: vec![],
        }
        .encode("t");
        let n = cdr.len() - 4;
        cdr[n..].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(PoseArrayMsg::decode(&cdr).is_err());
    }

    #[test]
    fn definitions_name_their_dependencies() {
        let image = definition(IMAGE).unwrap();
        assert!(image.starts_with("std_msgs/Header header\n"));
        assert!(image.contains(&format!("{SEPARATOR}\nMSG: builtin_interfaces/Time\nint32 sec\n")));
        assert!(
            definition(CAMERA_INFO)
                .unwrap()
                .contains("MSG: sensor_msgs/RegionOfInterest")
        );
        assert_eq!(decode_string(&encode_string("{\"a\":1}")).unwrap(), "{\"a\":1}");
    }
}
