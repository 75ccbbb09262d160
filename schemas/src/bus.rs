//! The robot bus: ropeline's Zenoh key space, the messages on it, and the MCAP topics they are
//! logged under.
//!
//! This is the contract between a robot (the simulator's robot node, or a bridge to a real robot)
//! and its clients (the collector, the active-round job). Everything here is plain data and byte
//! codecs; opening Zenoh sessions and writing MCAP files is the business of the stages.
//!
//! # Key space (version [`BUS_VERSION`])
//!
//! Every key starts with `ropeline/v1/<robot>/`, where `<robot>` is the robot's name (one Zenoh
//! chunk: no `/`, `*`, `$`, `?`, `#`). A bridge for a real robot publishes and answers the same keys.
//!
//! | key | kind | payload |
//! | --- | --- | --- |
//! | `camera/rgb` | publication | [`CameraImage`] `rgb8` as ROS 2 `sensor_msgs/msg/Image`, CDR |
//! | `camera/depth` | publication | [`CameraImage`] `32FC1` (metres from the camera) as above |
//! | `state` | publication | [`RobotState`], JSON |
//! | `events` | publication | [`RobotEvent`], JSON |
//! | `info` | queryable | no payload → [`RobotInfo`], JSON |
//! | `capture` | queryable | no payload → publishes one frame now, replies [`CaptureResult`], JSON |
//! | `execute` | queryable | [`ActionRequest`] → [`ActionResult`], or an error reply [`BusError`], JSON |
//! | `reset` | queryable | [`ResetRequest`] (simulator only: with a `rope_state` to place) → [`ResetResult`], or an error reply [`BusError`], JSON |
//! | `collector/actions` | publication | [`ActionProposal`], JSON: actions for the collector to run |
//!
//! Every camera sample carries a [`FrameHeader`] as its Zenoh attachment (16 bytes): the frame's
//! sequence number (its *frame id*, the same for the RGB and depth image of one frame) and its robot
//! time. The RGB and depth images of a frame are published back to back, RGB first.
//!
//! # Time
//!
//! All times are *robot time*: nanoseconds on the robot's own clock (`i64`, never negative; Unix
//! time on a real robot, the simulator starts at 2016-09-01 UTC). The simulator advances it as a
//! Baxter would (arm motion, settling), so one action takes about 30 s of robot time however fast
//! the simulation runs. Periodic frames and states fall on multiples of their period.
//!
//! # Deploying beyond loopback
//!
//! Tests and the default configuration only use `tcp/127.0.0.1:PORT` with multicast scouting and
//! gossip off. A real deployment listens on `tls/HOST:PORT` with certificates and access control
//! ([`crate::link`]: `--tls-ca`, `--tls-cert`, `--tls-key`, `--allow-client`, `--acl`).

use serde::{Deserialize, Serialize};

use crate::action::{Action, ActionError};
use crate::calibration::CameraCalibration;
use crate::geometry::{ImageSize, PixelPoint};
use crate::tables::Source;

/// Version of the key space and of every message on it.
pub const BUS_VERSION: u32 = 1;
/// First chunks of every key.
pub const KEY_PREFIX: &str = "ropeline/v1";
/// The robot name used when none is configured.
pub const DEFAULT_ROBOT: &str = "sim0";

/// MCAP topic of RGB camera frames ([`CameraImage`], ROS 2 `sensor_msgs/msg/Image`, CDR).
pub const TOPIC_RGB: &str = "/camera/rgb";
/// MCAP topic of depth camera frames ([`CameraImage`], `32FC1`).
pub const TOPIC_DEPTH: &str = "/camera/depth";
/// MCAP topic of [`RobotState`] messages.
pub const TOPIC_STATE: &str = "/robot/state";
/// MCAP topic of [`RobotEvent`] messages.
pub const TOPIC_EVENTS: &str = "/robot/events";
/// MCAP topic of the [`ActionRequest`]s the collector sent.
pub const TOPIC_ACTION_REQUEST: &str = "/collector/action_request";
/// MCAP topic of the [`ActionResult`]s the collector received.
pub const TOPIC_ACTION_RESULT: &str = "/collector/action_result";
/// MCAP topic of the [`ResetRequest`]s the collector sent.
pub const TOPIC_RESET_REQUEST: &str = "/collector/reset_request";
/// MCAP topic of the [`ResetResult`]s the collector received.
pub const TOPIC_RESET_RESULT: &str = "/collector/reset_result";
/// MCAP topic of the collector's own [`CollectorEvent`]s (robot silent, resumed, ...).
pub const TOPIC_COLLECTOR_EVENTS: &str = "/collector/events";
/// MCAP metadata record naming the robot, presets, seed, version and calibration.
pub const MCAP_METADATA_NAME: &str = "ropeline";
/// MCAP profile of ropeline logs (camera frames are ROS 2 messages).
pub const MCAP_PROFILE: &str = "ros2";

/// Bad input on the bus. Every message says what was wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BusCodecError {
    #[error("robot name {0:?} is not a single key chunk: use letters, digits, '-' and '_'")]
    BadRobotName(String),
    #[error("CDR image message is truncated: needed {needed} bytes at offset {offset}, message has {len}")]
    Truncated { offset: usize, needed: usize, len: usize },
    #[error("CDR image message has unsupported encapsulation {0:02x?}; expected little-endian CDR 00 01")]
    BadEncapsulation([u8; 2]),
    #[error("CDR string at offset {0} is not NUL-terminated UTF-8")]
    BadString(usize),
    #[error("image encoding {0:?} is not supported; use \"rgb8\" or \"32FC1\"")]
    BadPixelEncoding(String),
    #[error("image is big-endian; ropeline only reads little-endian images")]
    BigEndian,
    #[error("image {width}x{height} {encoding}: step {step} and {data_len} data bytes do not match")]
    BadLayout {
        width: u32,
        height: u32,
        encoding: String,
        step: u32,
        data_len: usize,
    },
    #[error("image stamp {sec} s {nanosec} ns is not a valid robot time")]
    BadStamp { sec: i32, nanosec: u32 },
    #[error("frame header must be {FRAME_HEADER_LEN} bytes, got {0}")]
    BadFrameHeader(usize),
    #[error("malformed {what} JSON: {message}")]
    Json { what: &'static str, message: String },
    #[error("invalid action request {action_id}: {source}")]
    InvalidAction { action_id: u64, source: ActionError },
}

/// The keys of one robot.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RobotKeys {
    robot: String,
}

impl RobotKeys {
    pub fn new(robot: &str) -> Result<Self, BusCodecError> {
        let ok = !robot.is_empty() && robot.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
        if ok {
            Ok(Self {
                robot: robot.to_owned(),
            })
        } else {
            Err(BusCodecError::BadRobotName(robot.to_owned()))
        }
    }

    pub fn robot(&self) -> &str {
        &self.robot
    }

    fn key(&self, suffix: &str) -> String {
        format!("{KEY_PREFIX}/{}/{suffix}", self.robot)
    }

    /// Every key of this robot (for one wildcard subscription).
    pub fn all(&self) -> String {
        self.key("**")
    }
    pub fn rgb(&self) -> String {
        self.key("camera/rgb")
    }
    pub fn depth(&self) -> String {
        self.key("camera/depth")
    }
    pub fn state(&self) -> String {
        self.key("state")
    }
    pub fn events(&self) -> String {
        self.key("events")
    }
    pub fn info(&self) -> String {
        self.key("info")
    }
    pub fn capture(&self) -> String {
        self.key("capture")
    }
    pub fn execute(&self) -> String {
        self.key("execute")
    }
    pub fn reset(&self) -> String {
        self.key("reset")
    }
    pub fn collector_actions(&self) -> String {
        self.key("collector/actions")
    }
    /// The simulator's true rope state as JSON, for evaluation only (a real robot has none and
    /// does not declare it; the robot node answers `unavailable` where its world cannot say).
    pub fn true_state(&self) -> String {
        self.key("sim/true_state")
    }
}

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

fn split_stamp(ns: i64) -> (i32, u32) {
    let ns = ns.max(0);
    let sec = (ns / 1_000_000_000).min(i64::from(i32::MAX)) as i32;
    (sec, (ns % 1_000_000_000) as u32)
}

fn join_stamp(sec: i32, nanosec: u32) -> Result<i64, BusCodecError> {
    if sec < 0 || nanosec >= 1_000_000_000 {
        return Err(BusCodecError::BadStamp { sec, nanosec });
    }
    Ok(i64::from(sec) * 1_000_000_000 + i64::from(nanosec))
}

/// Little-endian CDR (XCDR1) writer: primitives aligned to their size, relative to the byte after
/// the 4-byte encapsulation header.
struct CdrWriter {
    buf: Vec<u8>,
}

const CDR_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

impl CdrWriter {
    fn with_capacity(n: usize) -> Self {
        let mut buf = Vec::with_capacity(n);
        buf.extend_from_slice(&CDR_HEADER);
        Self { buf }
    }
    fn align(&mut self, n: usize) {
        while !(self.buf.len() - 4).is_multiple_of(n) {
            self.buf.push(0);
        }
    }
    fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }
    fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }
    fn bytes(&mut self, b: &[u8]) {
        self.u32(b.len() as u32);
        self.buf.extend_from_slice(b);
    }
    fn finish(self) -> Vec<u8> {
        self.buf
    }
}

struct CdrReader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> CdrReader<'a> {
    fn new(buf: &'a [u8]) -> Result<Self, BusCodecError> {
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
    fn u8(&mut self) -> Result<u8, BusCodecError> {
        Ok(self.take(1)?[0])
    }
    fn u32(&mut self) -> Result<u32, BusCodecError> {
        self.align(4)?;
        let b = self.take(4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    fn i32(&mut self) -> Result<i32, BusCodecError> {
        Ok(self.u32()? as i32)
    }
    fn string(&mut self) -> Result<String, BusCodecError> {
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
    fn bytes(&mut self) -> Result<&'a [u8], BusCodecError> {
        let len = self.u32()? as usize;
        self.take(len)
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

// ---------------------------------------------------------------------------------------------
// JSON messages.
// ---------------------------------------------------------------------------------------------

/// MCAP schema encoding of the JSON messages.
pub const JSON_SCHEMA_ENCODING: &str = "jsonschema";
/// MCAP message encoding of the JSON messages.
pub const JSON_MESSAGE_ENCODING: &str = "json";

/// A JSON message on the bus, with its MCAP schema.
pub trait JsonMessage: Serialize + for<'de> Deserialize<'de> {
    /// MCAP schema name, e.g. `ropeline.ActionRequest`.
    const SCHEMA_NAME: &'static str;
    /// The JSON Schema (draft 2020-12) of the message, documenting every field.
    const JSON_SCHEMA: &'static str;

    fn to_json(&self) -> Vec<u8> {
        // Serialising these plain structs cannot fail: no maps with non-string keys, no I/O.
        serde_json::to_vec(self).unwrap_or_default()
    }

    fn from_json(buf: &[u8]) -> Result<Self, BusCodecError> {
        serde_json::from_slice(buf).map_err(|e| BusCodecError::Json {
            what: Self::SCHEMA_NAME,
            message: e.to_string(),
        })
    }
}

/// A request to run one pick-and-place. Units: pixels of the robot's camera image (see
/// [`PixelPoint`]), radians, metres on the table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionRequest {
    /// Chosen by the client, unique within its run; repeating an id of a completed action returns
    /// that action's result again without moving the robot (so a lost reply can be retried).
    pub action_id: u64,
    /// Pick point, camera-image pixels, x right, y down.
    pub pick: PixelPoint,
    /// Drag direction, radians in [0, 2π), counter-clockwise from the table's +x axis.
    pub theta_rad: f64,
    /// Drag length on the table, metres in [0.01, 0.15].
    pub length_m: f64,
    /// How the action was chosen.
    pub source: Source,
}

impl ActionRequest {
    pub fn from_action(action_id: u64, action: &Action, source: Source) -> Self {
        Self {
            action_id,
            pick: action.pick(),
            theta_rad: action.theta(),
            length_m: action.length_m(),
            source,
        }
    }

    /// Checks every field against the camera image the pick refers to.
    pub fn validate(&self, image: ImageSize) -> Result<Action, BusCodecError> {
        Action::new(image, self.pick, self.theta_rad, self.length_m).map_err(|source| BusCodecError::InvalidAction {
            action_id: self.action_id,
            source,
        })
    }
}

impl JsonMessage for ActionRequest {
    const SCHEMA_NAME: &'static str = "ropeline.ActionRequest";
    const JSON_SCHEMA: &'static str = r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"ropeline.ActionRequest","description":"One pick-and-place: pick the rope at a camera pixel, lift 5 cm, move 5 cm above the drop point (pick displaced by length_m in direction theta_rad on the table), release.","type":"object","required":["action_id","pick","theta_rad","length_m","source"],"additionalProperties":false,"properties":{"action_id":{"type":"integer","minimum":0,"description":"Client-chosen id, unique in its run; repeating a completed id returns its result again."},"pick":{"type":"object","description":"Pick point in camera-image pixels: x right, y down, pixel (i,j) covers [i,i+1)x[j,j+1).","required":["x","y"],"properties":{"x":{"type":"number"},"y":{"type":"number"}}},"theta_rad":{"type":"number","minimum":0,"exclusiveMaximum":6.283185307179586,"description":"Drag direction, radians, counter-clockwise from the table frame's +x axis (image right)."},"length_m":{"type":"number","minimum":0.01,"maximum":0.15,"description":"Drag length on the table, metres."},"source":{"enum":["random","active","demo"],"description":"How the action was chosen."}}}"#;
}

/// What the robot reports for an action it accepted.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionResult {
    pub action_id: u64,
    /// `true` if the primitive ran; `false` if the physics failed and the world was reset.
    pub ok: bool,
    /// Why it failed, when `ok` is false.
    pub error: Option<String>,
    /// Whether the gripper closed on the rope (a pick that misses the rope lifts nothing).
    pub grasped: bool,
    /// Index of the rope segment grasped, counted from the clamped end.
    pub grasped_segment: Option<u32>,
    /// Whether the rope came to rest before the settle timeout.
    pub settled: bool,
    /// Robot time the arm started moving, ns.
    pub started_at_ns: i64,
    /// Robot time the rope had settled (or the settle timeout ran out), ns.
    pub settled_at_ns: i64,
    /// Frame id of the frame published just before the action started.
    pub frame_before: u64,
    /// Frame id of the frame published just after the rope settled.
    pub frame_after: u64,
    /// Physics steps the action took.
    pub physics_steps: u64,
    /// Whether the rope slipped out of the gripper before the drop point (pulled taut against
    /// the clamp), so the rope did not go where the action asked. Logs written before the field
    /// existed lack it and read as `false`.
    #[serde(default)]
    pub slipped: bool,
}

impl JsonMessage for ActionResult {
    const SCHEMA_NAME: &'static str = "ropeline.ActionResult";
    const JSON_SCHEMA: &'static str = r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"ropeline.ActionResult","description":"The robot's answer to an accepted ActionRequest.","type":"object","required":["action_id","ok","error","grasped","grasped_segment","settled","started_at_ns","settled_at_ns","frame_before","frame_after","physics_steps"],"additionalProperties":false,"properties":{"action_id":{"type":"integer","description":"The request's id."},"ok":{"type":"boolean","description":"True if the primitive ran; false if the physics failed and the robot reset the world."},"error":{"type":["string","null"],"description":"Why it failed, when ok is false."},"grasped":{"type":"boolean","description":"Whether the gripper closed on the rope."},"grasped_segment":{"type":["integer","null"],"description":"Rope segment grasped, counted from the clamped end."},"settled":{"type":"boolean","description":"Whether the rope came to rest before the settle timeout."},"started_at_ns":{"type":"integer","description":"Robot time the arm started moving, ns."},"settled_at_ns":{"type":"integer","description":"Robot time the rope settled (or the timeout ran out), ns."},"frame_before":{"type":"integer","description":"Frame id (camera sequence number) of the frame just before the action."},"frame_after":{"type":"integer","description":"Frame id of the frame just after the rope settled."},"physics_steps":{"type":"integer","description":"Physics steps the action took."},"slipped":{"type":"boolean","default":false,"description":"Whether the rope slipped out of the gripper before the drop point; absent (false) in logs written before the field existed."}}}"#;
}

/// A request to reset the rope: find the free end and pull the rope straight.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResetRequest {
    /// Client-chosen id, unique in its run.
    pub reset_id: u64,
    /// Why the client asks, e.g. `"every_50_actions"`, `"few_rope_pixels"`.
    pub reason: String,
    /// Simulator only: instead of pulling the rope straight, place it in this true state (a
    /// `ropeline_sim::RopeState` as JSON, opaque here), e.g. a demonstration's first state. A real
    /// robot refuses it with an `unavailable` error. Absent in an ordinary reset.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rope_state: Option<serde_json::Value>,
}

impl JsonMessage for ResetRequest {
    const SCHEMA_NAME: &'static str = "ropeline.ResetRequest";
    const JSON_SCHEMA: &'static str = r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"ropeline.ResetRequest","description":"Reset the rope: find its free end and pull it straight in a fixed direction.","type":"object","required":["reset_id","reason"],"additionalProperties":false,"properties":{"reset_id":{"type":"integer","minimum":0,"description":"Client-chosen id, unique in its run."},"reason":{"type":"string","description":"Why the client resets, e.g. every_50_actions or few_rope_pixels."},"rope_state":{"type":"object","description":"Simulator only: place the rope in this true state (a ropeline_sim RopeState) instead of pulling it straight; a real robot refuses it."}}}"#;
}

/// What the robot reports for a reset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResetResult {
    pub reset_id: u64,
    /// Robot time the reset started, ns.
    pub started_at_ns: i64,
    /// Robot time the rope had settled, ns.
    pub settled_at_ns: i64,
    /// Frame id of the frame just before the reset.
    pub frame_before: u64,
    /// Frame id of the frame just after it.
    pub frame_after: u64,
    pub physics_steps: u64,
}

impl JsonMessage for ResetResult {
    const SCHEMA_NAME: &'static str = "ropeline.ResetResult";
    const JSON_SCHEMA: &'static str = r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"ropeline.ResetResult","description":"The robot's answer to a ResetRequest.","type":"object","required":["reset_id","started_at_ns","settled_at_ns","frame_before","frame_after","physics_steps"],"additionalProperties":false,"properties":{"reset_id":{"type":"integer"},"started_at_ns":{"type":"integer","description":"Robot time the reset started, ns."},"settled_at_ns":{"type":"integer","description":"Robot time the rope settled, ns."},"frame_before":{"type":"integer","description":"Frame id of the frame just before the reset."},"frame_after":{"type":"integer","description":"Frame id of the frame just after it."},"physics_steps":{"type":"integer"}}}"#;
}

/// The reply to `capture`: the frame the robot just published.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CaptureResult {
    pub frame_id: u64,
    pub stamp_ns: i64,
}

impl JsonMessage for CaptureResult {
    const SCHEMA_NAME: &'static str = "ropeline.CaptureResult";
    const JSON_SCHEMA: &'static str = r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"ropeline.CaptureResult","type":"object","required":["frame_id","stamp_ns"],"properties":{"frame_id":{"type":"integer","description":"Frame id of the frame just published."},"stamp_ns":{"type":"integer","description":"Its robot time, ns."}}}"#;
}

/// Gripper pose in the table frame (see [`TablePoint`](crate::geometry::TablePoint)).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GripperPose {
    /// Metres, table frame.
    pub x_m: f64,
    pub y_m: f64,
    /// Height above the table, metres.
    pub z_m: f64,
    /// Whether the gripper's fingers are closed.
    pub closed: bool,
}

/// The robot's state, published at the state rate of robot time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotState {
    /// Robot time, ns.
    pub stamp_ns: i64,
    pub gripper: GripperPose,
    /// The action (or reset, as `reset:<id>`) in progress, if any.
    pub busy_with: Option<String>,
}

impl JsonMessage for RobotState {
    const SCHEMA_NAME: &'static str = "ropeline.RobotState";
    const JSON_SCHEMA: &'static str = r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"ropeline.RobotState","description":"Robot state, published at the state rate of robot time.","type":"object","required":["stamp_ns","gripper","busy_with"],"additionalProperties":false,"properties":{"stamp_ns":{"type":"integer","description":"Robot time, ns."},"gripper":{"type":"object","required":["x_m","y_m","z_m","closed"],"properties":{"x_m":{"type":"number","description":"Table frame x, metres (image right)."},"y_m":{"type":"number","description":"Table frame y, metres (image up)."},"z_m":{"type":"number","description":"Height above the table, metres."},"closed":{"type":"boolean","description":"Whether the fingers are closed."}}},"busy_with":{"type":["string","null"],"description":"action:<id> or reset:<id> in progress, or null when idle."}}}"#;
}

/// Something that happened on the robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum EventKind {
    NodeStarted,
    ActionStarted {
        action_id: u64,
    },
    ActionFinished {
        action_id: u64,
        ok: bool,
    },
    ResetStarted {
        reset_id: u64,
    },
    ResetFinished {
        reset_id: u64,
    },
    /// The physics went unstable; `recovered` says whether the world reset itself successfully.
    PhysicsUnstable {
        reason: String,
        recovered: bool,
    },
    /// A request was refused (bad payload or values); the node keeps serving.
    RequestRejected {
        key: String,
        message: String,
    },
}

/// An event on the robot, with its robot time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotEvent {
    pub stamp_ns: i64,
    pub event: EventKind,
}

impl JsonMessage for RobotEvent {
    const SCHEMA_NAME: &'static str = "ropeline.RobotEvent";
    const JSON_SCHEMA: &'static str = r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"ropeline.RobotEvent","type":"object","required":["stamp_ns","event"],"properties":{"stamp_ns":{"type":"integer","description":"Robot time, ns."},"event":{"type":"object","required":["kind"],"description":"kind is one of node_started, action_started {action_id}, action_finished {action_id, ok}, reset_started {reset_id}, reset_finished {reset_id}, physics_unstable {reason, recovered}, request_rejected {key, message}.","properties":{"kind":{"enum":["node_started","action_started","action_finished","reset_started","reset_finished","physics_unstable","request_rejected"]}}}}}"#;
}

/// An error reply from a queryable.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BusError {
    /// `malformed` (payload not the expected JSON), `invalid` (values out of range), `too_large`
    /// (a payload over the node's limit), `busy` (the node's queue is full: retry), `unavailable`
    /// (the robot cannot do this), or `internal` (a fault of the node's own).
    pub kind: String,
    /// What was wrong and what to do.
    pub message: String,
}

impl JsonMessage for BusError {
    const SCHEMA_NAME: &'static str = "ropeline.BusError";
    const JSON_SCHEMA: &'static str = r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"ropeline.BusError","type":"object","required":["kind","message"],"properties":{"kind":{"enum":["malformed","invalid","too_large","busy","unavailable","internal"]},"message":{"type":"string"}}}"#;
}

/// What a robot is: answered by `info`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotInfo {
    pub bus_version: u32,
    pub robot: String,
    /// Changes every time the node starts (so clients notice a restart).
    pub session: u64,
    pub calibration: CameraCalibration,
    /// Rope preset name (`red`, `white_jute`, `black_cotton`) or a description of a real rope.
    pub rope: String,
    /// Table preset name (`green`, `white`).
    pub table: String,
    pub seed: u64,
    pub frame_rate_hz: f64,
    pub state_rate_hz: f64,
    pub software_version: String,
    /// The robot's clock now, ns.
    pub robot_time_ns: i64,
}

impl JsonMessage for RobotInfo {
    const SCHEMA_NAME: &'static str = "ropeline.RobotInfo";
    const JSON_SCHEMA: &'static str = r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"ropeline.RobotInfo","type":"object","required":["bus_version","robot","session","calibration","rope","table","seed","frame_rate_hz","state_rate_hz","software_version","robot_time_ns"]}"#;
}

/// An action for the collector to run, published on `collector/actions` by e.g. the active-round job.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionProposal {
    /// Pick point, camera-image pixels.
    pub pick: PixelPoint,
    /// Radians in [0, 2π).
    pub theta_rad: f64,
    /// Metres in [0.01, 0.15].
    pub length_m: f64,
    pub source: Source,
}

impl JsonMessage for ActionProposal {
    const SCHEMA_NAME: &'static str = "ropeline.ActionProposal";
    const JSON_SCHEMA: &'static str = r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"ropeline.ActionProposal","type":"object","required":["pick","theta_rad","length_m","source"],"properties":{"pick":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"}}},"theta_rad":{"type":"number"},"length_m":{"type":"number"},"source":{"enum":["random","active","demo"]}}}"#;
}

/// Something the collector noticed (robot silent, robot back, file rotated).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CollectorEvent {
    /// The collector's log time of the event, ns (robot time plus the restart offset).
    pub stamp_ns: i64,
    /// `robot_silent`, `robot_back`, `robot_restarted`, `action_retried`, `action_dropped`,
    /// `frame_missing`.
    pub kind: String,
    /// The action concerned, if any.
    pub action_id: Option<u64>,
    pub message: String,
}

impl JsonMessage for CollectorEvent {
    const SCHEMA_NAME: &'static str = "ropeline.CollectorEvent";
    const JSON_SCHEMA: &'static str = r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"ropeline.CollectorEvent","type":"object","required":["stamp_ns","kind","action_id","message"],"properties":{"stamp_ns":{"type":"integer","description":"Log time, ns."},"kind":{"enum":["robot_silent","robot_back","robot_restarted","action_retried","action_dropped","frame_missing"]},"action_id":{"type":["integer","null"],"description":"The action concerned, if any."},"message":{"type":"string"}}}"#;
}

/// The topics of a ropeline MCAP log, each with its schema.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum McapTopic {
    Rgb,
    Depth,
    State,
    Events,
    ActionRequest,
    ActionResult,
    ResetRequest,
    ResetResult,
    CollectorEvents,
}

impl McapTopic {
    pub const ALL: [McapTopic; 9] = [
        McapTopic::Rgb,
        McapTopic::Depth,
        McapTopic::State,
        McapTopic::Events,
        McapTopic::ActionRequest,
        McapTopic::ActionResult,
        McapTopic::ResetRequest,
        McapTopic::ResetResult,
        McapTopic::CollectorEvents,
    ];

    pub fn name(self) -> &'static str {
        match self {
            McapTopic::Rgb => TOPIC_RGB,
            McapTopic::Depth => TOPIC_DEPTH,
            McapTopic::State => TOPIC_STATE,
            McapTopic::Events => TOPIC_EVENTS,
            McapTopic::ActionRequest => TOPIC_ACTION_REQUEST,
            McapTopic::ActionResult => TOPIC_ACTION_RESULT,
            McapTopic::ResetRequest => TOPIC_RESET_REQUEST,
            McapTopic::ResetResult => TOPIC_RESET_RESULT,
            McapTopic::CollectorEvents => TOPIC_COLLECTOR_EVENTS,
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|t| t.name() == name)
    }

    /// `(schema name, schema encoding, schema text, message encoding)`.
    pub fn schema(self) -> (&'static str, &'static str, &'static str, &'static str) {
        let json = |name, text| (name, JSON_SCHEMA_ENCODING, text, JSON_MESSAGE_ENCODING);
        match self {
            McapTopic::Rgb | McapTopic::Depth => (
                IMAGE_SCHEMA_NAME,
                IMAGE_SCHEMA_ENCODING,
                IMAGE_SCHEMA_TEXT,
                IMAGE_MESSAGE_ENCODING,
            ),
            McapTopic::State => json(RobotState::SCHEMA_NAME, RobotState::JSON_SCHEMA),
            McapTopic::Events => json(RobotEvent::SCHEMA_NAME, RobotEvent::JSON_SCHEMA),
            McapTopic::ActionRequest => json(ActionRequest::SCHEMA_NAME, ActionRequest::JSON_SCHEMA),
            McapTopic::ActionResult => json(ActionResult::SCHEMA_NAME, ActionResult::JSON_SCHEMA),
            McapTopic::ResetRequest => json(ResetRequest::SCHEMA_NAME, ResetRequest::JSON_SCHEMA),
            McapTopic::ResetResult => json(ResetResult::SCHEMA_NAME, ResetResult::JSON_SCHEMA),
            McapTopic::CollectorEvents => json(CollectorEvent::SCHEMA_NAME, CollectorEvent::JSON_SCHEMA),
        }
    }
}

/// The MCAP metadata record (`name` = [`MCAP_METADATA_NAME`]) of every log file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LogMetadata {
    pub robot: String,
    pub rope: String,
    pub table: String,
    pub robot_seed: u64,
    pub collector_seed: u64,
    pub software_version: String,
    pub bus_version: u32,
    pub calibration: CameraCalibration,
    /// The collection round: 0 for random collection, k for active round k. Written as the
    /// `round` key only when non-zero, so round-0 logs are unchanged (ingest reads absent as 0).
    #[serde(default)]
    pub round: u32,
}

impl LogMetadata {
    /// As MCAP metadata: string keys and values; the calibration is JSON.
    pub fn to_map(&self) -> std::collections::BTreeMap<String, String> {
        let calibration = serde_json::to_string(&self.calibration).unwrap_or_default();
        let round = (self.round != 0).then(|| ("round", self.round.to_string()));
        [
            ("robot", self.robot.clone()),
            ("rope", self.rope.clone()),
            ("table", self.table.clone()),
            ("robot_seed", self.robot_seed.to_string()),
            ("collector_seed", self.collector_seed.to_string()),
            ("software_version", self.software_version.clone()),
            ("bus_version", self.bus_version.to_string()),
            ("calibration", calibration),
        ]
        .into_iter()
        .chain(round)
        .map(|(k, v)| (k.to_owned(), v))
        .collect()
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

    #[test]
    fn json_messages_round_trip() {
        let req = ActionRequest {
            action_id: 7,
            pick: PixelPoint::new(10.5, 20.25),
            theta_rad: 1.0,
            length_m: 0.05,
            source: Source::Random,
        };
        let json = req.to_json();
        assert_eq!(ActionRequest::from_json(&json).unwrap(), req);
        let text = String::from_utf8(json).unwrap();
        assert!(text.contains("\"source\":\"random\""), "{text}");
        let ev = RobotEvent {
            stamp_ns: 3,
            event: EventKind::ActionFinished { action_id: 7, ok: true },
        };
        assert_eq!(RobotEvent::from_json(&ev.to_json()).unwrap(), ev);
        assert!(
            String::from_utf8(ev.to_json())
                .unwrap()
                .contains("\"kind\":\"action_finished\"")
        );
    }

    #[test]
    fn malformed_json_is_an_error_that_names_the_message() {
        for bad in [
            &b""[..],
            b"{",
            b"null",
            b"{\"action_id\":-1}",
            b"\xff\xfe",
            b"{\"action_id\":1,\"pick\":{\"x\":1,\"y\":2},\"theta_rad\":1,\"length_m\":0.05,\"source\":\"bogus\"}",
        ] {
            let err = ActionRequest::from_json(bad).unwrap_err();
            assert!(err.to_string().contains("ropeline.ActionRequest"), "{err}");
        }
    }

    #[test]
    fn requests_are_validated_against_the_image() {
        let img = ImageSize::new(120, 120);
        let ok = ActionRequest {
            action_id: 1,
            pick: PixelPoint::new(5.0, 5.0),
            theta_rad: 0.5,
            length_m: 0.1,
            source: Source::Demo,
        };
        assert!(ok.validate(img).is_ok());
        let cases = [
            ActionRequest {
                pick: PixelPoint::new(120.0, 5.0),
                ..ok.clone()
            },
            ActionRequest {
                pick: PixelPoint::new(f64::NAN, 5.0),
                ..ok.clone()
            },
            ActionRequest {
                length_m: 0.2,
                ..ok.clone()
            },
            ActionRequest {
                length_m: 0.005,
                ..ok.clone()
            },
            ActionRequest {
                theta_rad: 7.0,
                ..ok.clone()
            },
            ActionRequest {
                theta_rad: -0.1,
                ..ok.clone()
            },
        ];
        for c in cases {
            let err = c.validate(img).unwrap_err();
            assert!(
                matches!(err, BusCodecError::InvalidAction { action_id: 1, .. }),
                "{err}"
            );
        }
    }

    #[test]
    fn json_schemas_are_valid_json() {
        for s in [
            ActionRequest::JSON_SCHEMA,
            ActionResult::JSON_SCHEMA,
            ResetRequest::JSON_SCHEMA,
            ResetResult::JSON_SCHEMA,
            CaptureResult::JSON_SCHEMA,
            RobotState::JSON_SCHEMA,
            RobotEvent::JSON_SCHEMA,
            BusError::JSON_SCHEMA,
            RobotInfo::JSON_SCHEMA,
            ActionProposal::JSON_SCHEMA,
            CollectorEvent::JSON_SCHEMA,
        ] {
            serde_json::from_str::<serde_json::Value>(s).unwrap();
        }
    }

    #[test]
    fn reset_requests_carry_an_optional_rope_state() {
        // An ordinary reset reads and writes exactly as before the field existed.
        let plain = ResetRequest::from_json(br#"{"reset_id":3,"reason":"every_n_actions"}"#).unwrap();
        assert_eq!(plain.rope_state, None);
        assert_eq!(
            String::from_utf8(plain.to_json()).unwrap(),
            r#"{"reset_id":3,"reason":"every_n_actions"}"#
        );
        let state = serde_json::json!({"segments": [{"x": 0.1, "y": 0.2, "z": 0.0065}], "radius_m": 0.0065});
        let to_state = ResetRequest {
            reset_id: 4,
            reason: "demonstration_start".into(),
            rope_state: Some(state.clone()),
        };
        let back = ResetRequest::from_json(&to_state.to_json()).unwrap();
        assert_eq!(back, to_state);
        assert_eq!(back.rope_state, Some(state));
        assert!(ResetRequest::from_json(br#"{"reset_id":1,"reason":"x","rope":1}"#).is_err());
    }

    #[test]
    fn action_results_carry_slips_and_old_results_without_the_field_still_decode() {
        // An action result exactly as logs written before `slipped` existed carry it.
        let old = br#"{"action_id":5,"ok":true,"error":null,"grasped":true,"grasped_segment":12,"settled":true,"started_at_ns":1000,"settled_at_ns":31000,"frame_before":7,"frame_after":9,"physics_steps":170}"#;
        let decoded = ActionResult::from_json(old).unwrap();
        assert!(!decoded.slipped);
        assert_eq!(
            (decoded.action_id, decoded.grasped_segment, decoded.frame_after),
            (5, Some(12), 9)
        );

        let slipped = ActionResult {
            slipped: true,
            ..decoded
        };
        let json = String::from_utf8(slipped.to_json()).unwrap();
        assert!(json.contains("\"slipped\":true"), "{json}");
        assert_eq!(ActionResult::from_json(json.as_bytes()).unwrap(), slipped);

        let schema: serde_json::Value = serde_json::from_str(ActionResult::JSON_SCHEMA).unwrap();
        assert_eq!(schema["properties"]["slipped"]["type"], "boolean");
        let required = schema["required"].as_array().unwrap();
        assert!(
            !required.iter().any(|r| r == "slipped"),
            "old logs lack it: {required:?}"
        );
        assert!(required.iter().any(|r| r == "physics_steps"));
    }

    #[test]
    fn robot_names_are_single_key_chunks() {
        assert_eq!(RobotKeys::new("sim0").unwrap().execute(), "ropeline/v1/sim0/execute");
        for bad in ["", "a/b", "a*", "x y", "$x"] {
            assert!(RobotKeys::new(bad).is_err(), "{bad}");
        }
    }
}
