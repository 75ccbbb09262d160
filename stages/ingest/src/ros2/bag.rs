//! Writing rosbag2 recordings the way rosbag2_storage_mcap does, for tests and the benchmark:
//! header profile `ros2`, one `ros2msg` schema per type holding its full definition, `cdr`
//! channels with their `offered_qos_profiles`, every message's `sequence` 0, log time = receive
//! time and publish time the same, `header.stamp` inside the CDR, chunks with a chunk index in the
//! summary (zstd-compressed, as the plugin writes with its `zstd_fast` or `zstd_small` preset; its
//! default leaves chunks uncompressed), and the `rosbag2` metadata record (`serialized_metadata`) at close. Topic type
//! hashes (`topic_type_hash`, written from ROS 2 Iron on) are not written, as Humble's rosbag2 does.
//!
//! [`BagWriter::create_folder`] writes a bag folder as `ros2 bag record --max-bag-size` does:
//! split files `<name>_0.mcap`, `<name>_1.mcap`, … each opened when the one before has reached
//! the size, every topic declared again in each, and `metadata.yaml` naming them at the end.
//!
//! [`write_synthetic_bag`] records a RealSense-style camera (colour, aligned depth, camera info
//! at a fixed rate) over a red rope on a green table that moves with every pick-and-place action,
//! actions published as JSON strings, with optional faults; it returns what a correct ingest takes
//! from it.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use ropeline_schemas::{ImageSize, PixelPoint};

use super::image::{ColourEncoding, DepthEncoding};
use super::msgs::{self, CameraInfoMsg, CompressedImageMsg, ImageMsg};

/// QoS of a sensor topic as rosbag2 records it (reliable, volatile, keep last).
const QOS_YAML: &str = "- history: 3\n  depth: 0\n  reliability: 1\n  durability: 2\n  deadline:\n    sec: 9223372036\n    nsec: 854775807\n  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n  liveliness: 1\n  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n  avoid_ros_namespace_conventions: false";

/// rosbag2_storage_mcap's default chunk size.
pub const ROSBAG2_CHUNK_BYTES: u64 = 768 * 1024;

/// An MCAP writer that writes what rosbag2 writes: one file, or a bag folder of split files.
pub struct BagWriter {
    writer: mcap::Writer<BufWriter<File>>,
    chunk_bytes: u64,
    compression: Option<mcap::Compression>,
    schemas: BTreeMap<String, u16>,
    /// Every schema and channel declared, to declare again in each split file.
    declared: Vec<Declared>,
    topics: Vec<(String, String, u64)>,
    channels: BTreeMap<u16, usize>,
    first_ns: Option<u64>,
    last_ns: u64,
    file_name: String,
    /// The current file's log-time range, messages and message bytes.
    file: FileStats,
    split: Option<Split>,
    /// The split files closed so far.
    closed: Vec<(String, FileStats)>,
}

enum Declared {
    Schema {
        name: String,
        encoding: String,
        text: String,
    },
    Channel {
        schema: u16,
        topic: String,
    },
}

#[derive(Debug, Clone, Copy, Default)]
struct FileStats {
    first_ns: Option<u64>,
    last_ns: u64,
    messages: u64,
    bytes: u64,
}

struct Split {
    dir: std::path::PathBuf,
    name: String,
    max_bytes: u64,
}

fn open_mcap(
    path: &Path,
    chunk_bytes: u64,
    compression: Option<mcap::Compression>,
) -> mcap::McapResult<mcap::Writer<BufWriter<File>>> {
    mcap::WriteOptions::new()
        .profile(super::PROFILE)
        .library("rosbag2 (ropeline test writer)")
        .compression(compression)
        .chunk_size(Some(chunk_bytes))
        .create(BufWriter::new(File::create(path)?))
}

impl BagWriter {
    pub fn create(path: &Path, chunk_bytes: u64, compression: Option<mcap::Compression>) -> mcap::McapResult<Self> {
        let file_name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        Self::open(path, file_name, chunk_bytes, compression, None)
    }

    /// A bag folder `dir` (created) whose split files are `<name>_<n>.mcap`, each closed once its
    /// messages reach `max_bag_bytes` (rosbag2's `--max-bag-size`); [`BagWriter::finish`] writes
    /// its `metadata.yaml`.
    pub fn create_folder(
        dir: &Path,
        name: &str,
        max_bag_bytes: u64,
        chunk_bytes: u64,
        compression: Option<mcap::Compression>,
    ) -> mcap::McapResult<Self> {
        std::fs::create_dir_all(dir)?;
        let split = Split {
            dir: dir.to_path_buf(),
            name: name.to_string(),
            max_bytes: max_bag_bytes.max(1),
        };
        let file_name = format!("{name}_0.mcap");
        Self::open(&dir.join(&file_name), file_name, chunk_bytes, compression, Some(split))
    }

    fn open(
        path: &Path,
        file_name: String,
        chunk_bytes: u64,
        compression: Option<mcap::Compression>,
        split: Option<Split>,
    ) -> mcap::McapResult<Self> {
        Ok(Self {
            writer: open_mcap(path, chunk_bytes, compression)?,
            chunk_bytes,
            compression,
            schemas: BTreeMap::new(),
            declared: Vec::new(),
            topics: Vec::new(),
            channels: BTreeMap::new(),
            first_ns: None,
            last_ns: 0,
            file_name,
            file: FileStats::default(),
            split,
            closed: Vec::new(),
        })
    }

    /// Closes the current split file and opens the next, declaring every schema and channel
    /// again in the same order, so their ids are the same.
    fn next_split(&mut self) -> mcap::McapResult<()> {
        let Some(split) = &self.split else { return Ok(()) };
        let file_name = format!("{}_{}.mcap", split.name, self.closed.len() + 1);
        let next = open_mcap(&split.dir.join(&file_name), self.chunk_bytes, self.compression)?;
        let mut done = std::mem::replace(&mut self.writer, next);
        let closed_name = std::mem::replace(&mut self.file_name, file_name);
        done.write_metadata(&self.rosbag2_record(&closed_name))?;
        done.finish()?;
        self.closed.push((closed_name, std::mem::take(&mut self.file)));
        for d in &self.declared {
            match d {
                Declared::Schema { name, encoding, text } => {
                    self.writer.add_schema(name, encoding, text.as_bytes())?;
                }
                Declared::Channel { schema, topic } => {
                    let metadata = BTreeMap::from([("offered_qos_profiles".to_string(), QOS_YAML.to_string())]);
                    self.writer.add_channel(*schema, topic, "cdr", &metadata)?;
                }
            }
        }
        Ok(())
    }

    fn add_schema(&mut self, name: &str, encoding: &str, text: &str) -> mcap::McapResult<u16> {
        let id = self.writer.add_schema(name, encoding, text.as_bytes())?;
        self.declared.push(Declared::Schema {
            name: name.to_string(),
            encoding: encoding.to_string(),
            text: text.to_string(),
        });
        Ok(id)
    }

    /// Declares `topic` of `type_name` (one this crate has the definition of); returns its channel.
    pub fn add_topic(&mut self, topic: &str, type_name: &str) -> mcap::McapResult<u16> {
        let schema = match self.schemas.get(type_name) {
            Some(id) => *id,
            None => {
                let text = msgs::definition(type_name)
                    .ok_or_else(|| mcap::McapError::ConflictingSchemas(format!("no definition of {type_name}")))?;
                let id = self.add_schema(type_name, "ros2msg", &text)?;
                self.schemas.insert(type_name.to_string(), id);
                id
            }
        };
        self.add_channel(schema, topic, type_name)
    }

    /// Declares a topic whose schema is in another encoding (rosbag2 from Jazzy on writes
    /// `ros2idl` for types defined in `.idl` files).
    pub fn add_topic_with_schema(
        &mut self,
        topic: &str,
        type_name: &str,
        encoding: &str,
        text: &str,
    ) -> mcap::McapResult<u16> {
        let schema = self.add_schema(type_name, encoding, text)?;
        self.add_channel(schema, topic, type_name)
    }

    fn add_channel(&mut self, schema: u16, topic: &str, type_name: &str) -> mcap::McapResult<u16> {
        let metadata = BTreeMap::from([("offered_qos_profiles".to_string(), QOS_YAML.to_string())]);
        let id = self.writer.add_channel(schema, topic, "cdr", &metadata)?;
        self.declared.push(Declared::Channel {
            schema,
            topic: topic.to_string(),
        });
        self.channels.insert(id, self.topics.len());
        self.topics.push((topic.to_string(), type_name.to_string(), 0));
        Ok(id)
    }

    /// Writes one message received at `log_time_ns` (into the next split file if the current one
    /// is full).
    pub fn write(&mut self, channel: u16, log_time_ns: u64, cdr: &[u8]) -> mcap::McapResult<()> {
        if self.split.as_ref().is_some_and(|s| self.file.bytes >= s.max_bytes) {
            self.next_split()?;
        }
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: 0,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        self.writer.write_to_known_channel(&header, cdr)?;
        if let Some(t) = self.channels.get(&channel).and_then(|&i| self.topics.get_mut(i)) {
            t.2 += 1;
        }
        self.first_ns = Some(self.first_ns.map_or(log_time_ns, |f| f.min(log_time_ns)));
        self.last_ns = self.last_ns.max(log_time_ns);
        let f = &mut self.file;
        f.first_ns = Some(f.first_ns.map_or(log_time_ns, |t| t.min(log_time_ns)));
        f.last_ns = f.last_ns.max(log_time_ns);
        f.messages += 1;
        f.bytes += cdr.len() as u64;
        Ok(())
    }

    /// Writes the `rosbag2` metadata record and closes the file; of a bag folder, writes its
    /// `metadata.yaml` too.
    pub fn finish(mut self) -> mcap::McapResult<()> {
        let name = self.file_name.clone();
        self.writer.write_metadata(&self.rosbag2_record(&name))?;
        self.writer.finish()?;
        if let Some(split) = &self.split {
            let mut files = std::mem::take(&mut self.closed);
            files.push((name, self.file));
            std::fs::write(
                split.dir.join(super::bagdir::METADATA_FILE),
                self.serialized_metadata(&files),
            )?;
        }
        Ok(())
    }

    /// The `rosbag2` metadata record rosbag2_storage_mcap writes at the end of each file.
    fn rosbag2_record(&self, file_name: &str) -> mcap::records::Metadata {
        let one = [(file_name.to_string(), self.file)];
        mcap::records::Metadata {
            name: "rosbag2".into(),
            metadata: BTreeMap::from([("serialized_metadata".to_string(), self.serialized_metadata(&one))]),
        }
    }

    /// rosbag2's bag metadata (as in `metadata.yaml`) for these files.
    fn serialized_metadata(&self, files: &[(String, FileStats)]) -> String {
        let first = self.first_ns.unwrap_or(0);
        let count: u64 = self.topics.iter().map(|t| t.2).sum();
        let mut y = format!(
            "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: mcap\n  duration:\n    nanoseconds: {}\n  starting_time:\n    nanoseconds_since_epoch: {first}\n  message_count: {count}\n  topics_with_message_count:\n",
            self.last_ns.saturating_sub(first)
        );
        for (topic, type_name, n) in &self.topics {
            let qos = QOS_YAML.replace('\n', "\\n");
            y.push_str(&format!(
                "    - topic_metadata:\n        name: {topic}\n        type: {type_name}\n        serialization_format: cdr\n        offered_qos_profiles: \"{qos}\"\n      message_count: {n}\n"
            ));
        }
        y.push_str("  compression_format: \"\"\n  compression_mode: \"\"\n  relative_file_paths:\n");
        for (name, _) in files {
            y.push_str(&format!("    - {name}\n"));
        }
        y.push_str("  files:\n");
        for (name, f) in files {
            let start = f.first_ns.unwrap_or(first);
            y.push_str(&format!(
                "    - path: {name}\n      starting_time:\n        nanoseconds_since_epoch: {start}\n      duration:\n        nanoseconds: {}\n      message_count: {}\n",
                f.last_ns.saturating_sub(start),
                f.messages
            ));
        }
        y.push_str("  custom_data: ~\n  ros_distro: humble\n");
        y
    }
}

/// RealSense-style topic names (realsense2_camera with `align_depth`).
pub const COLOUR_TOPIC: &str = "/camera/color/image_raw";
pub const DEPTH_TOPIC: &str = "/camera/aligned_depth_to_color/image_raw";
pub const CAMERA_INFO_TOPIC: &str = "/camera/color/camera_info";
pub const ACTION_TOPIC: &str = "/rope/action";

/// Faults a synthetic recording can carry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BagFault {
    /// One colour frame while action `n` runs is in `yuv422`.
    UnknownEncoding(u64),
    /// Action `n` has no done message.
    NoDone(u64),
    /// One colour frame while action `n` runs is stamped before the frame before it.
    StampBackwards(u64),
    /// The depth image of action `n`'s before frame is half the colour frame's size.
    DepthSize(u64),
}

/// What to record.
#[derive(Debug, Clone)]
pub struct BagSpec {
    pub size: ImageSize,
    pub fps: f64,
    pub actions: u64,
    /// From an action's start to its done message, seconds.
    pub action_s: f64,
    /// After the done message the rope still moves for this long (those frames show it a pixel
    /// off its final place), seconds.
    pub settle_s: f64,
    /// Rest between the rope settling and the next start, seconds.
    pub idle_s: f64,
    pub colour: ColourEncoding,
    /// Colour frames as `sensor_msgs/msg/CompressedImage` PNG (image_transport's `png`) instead.
    pub png: bool,
    /// Bytes of padding at the end of every image row.
    pub row_padding: u32,
    pub depth: Option<DepthEncoding>,
    pub camera_info: bool,
    /// Actions as `geometry_msgs/msg/PoseArray` (pick and place in table metres at the start, an
    /// empty one when done) instead of JSON strings.
    pub pose_array: bool,
    /// A reset message after every this many actions (0: never).
    pub reset_every: u64,
    /// Table width the image spans, metres (the calibration is top-down).
    pub table_width_m: f64,
    pub chunk_bytes: u64,
    pub compression: Option<mcap::Compression>,
    pub faults: Vec<BagFault>,
}

impl Default for BagSpec {
    fn default() -> Self {
        Self {
            size: ImageSize::new(96, 72),
            fps: 30.0,
            actions: 6,
            action_s: 1.0,
            settle_s: 0.5,
            idle_s: 0.4,
            colour: ColourEncoding::Rgb8,
            png: false,
            row_padding: 0,
            depth: Some(DepthEncoding::Millimetres16),
            camera_info: true,
            pose_array: false,
            reset_every: 0,
            table_width_m: 0.5,
            chunk_bytes: ROSBAG2_CHUNK_BYTES,
            compression: Some(mcap::Compression::Zstd),
            faults: Vec::new(),
        }
    }
}

impl BagSpec {
    /// The table-to-image homography the recording's camera has (for `[ingest.ros2] table_to_image`).
    pub fn table_to_image(&self) -> [[f64; 3]; 3] {
        ropeline_schemas::CameraCalibration::top_down(self.size, self.table_width_m)
            .map(|c| c.table_to_image)
            .unwrap_or([[0.0; 3]; 3])
    }
}

/// One action as recorded, and the frames a correct ingest takes for it.
#[derive(Debug, Clone, PartialEq)]
pub struct WrittenAction {
    pub id: u64,
    pub pick: PixelPoint,
    pub place: PixelPoint,
    pub start_ns: i64,
    pub done_ns: i64,
    /// Whether it has both a start and a done message.
    pub complete: bool,
    /// Its episode (count of resets before it).
    pub episode: u32,
    pub before_stamp_ns: i64,
    pub after_stamp_ns: i64,
    /// BLAKE3 of the before and after frames as packed rgb8.
    pub before_rgb: [u8; 32],
    pub after_rgb: [u8; 32],
    /// Whether the before frame's depth image is the colour frame's size.
    pub before_has_depth: bool,
}

/// What was written.
#[derive(Debug, Clone, Default)]
pub struct BagSummary {
    pub actions: Vec<WrittenAction>,
    pub frames: u64,
    pub resets: u64,
}

/// Where the rope is, and when: actions in time order.
struct Timeline {
    spec: BagSpec,
    starts: Vec<i64>,
    ys: Vec<u32>,
    t0: i64,
    period: i64,
}

const T0_NS: i64 = 1_700_000_000_000_000_000;
/// Colour frames arrive this long after their stamp; depth a millisecond later; actions 1 ms.
const LATENCY_NS: i64 = 8_000_000;

impl Timeline {
    fn new(spec: &BagSpec) -> Self {
        let period = (1e9 / spec.fps.max(1.0)) as i64;
        let ns = |s: f64| (s * 1e9) as i64;
        let h = spec.size.height;
        let mut ys = vec![h / 2];
        let mut starts = Vec::new();
        // Half a frame after a frame's stamp, so "stamped before" never ties.
        let mut t = T0_NS + 3 * period + period / 2;
        for k in 0..spec.actions {
            starts.push(t);
            // 10 to 14 pixels up or down, staying off the image's edges: a drag of 1 to 15 cm at
            // the image sizes the tests and the bench use.
            let (y, d) = (ys[k as usize], 10 + (k as u32 * 7) % 5);
            let down = y + d + 8 < h && (k % 2 == 0 || y < d + 6);
            ys.push(if down { y + d } else { y - d });
            t += ns(spec.action_s) + ns(spec.settle_s) + ns(spec.idle_s);
        }
        Self {
            spec: spec.clone(),
            starts,
            ys,
            t0: T0_NS,
            period,
        }
    }

    fn done(&self, k: usize) -> i64 {
        self.starts[k] + (self.spec.action_s * 1e9) as i64
    }

    fn end(&self) -> i64 {
        let last = self.starts.len().saturating_sub(1);
        self.starts.get(last).map_or(self.t0, |_| self.done(last)) + ((self.spec.settle_s + 0.5) * 1e9) as i64
    }

    /// The rope's row at time `t`, and whether it is at rest there.
    fn rope_at(&self, t: i64) -> u32 {
        let settle = (self.spec.settle_s * 1e9) as i64;
        let mut y = self.ys[0];
        for (k, &start) in self.starts.iter().enumerate() {
            if t < start {
                break;
            }
            let (from, to) = (self.ys[k], self.ys[k + 1]);
            y = if t < self.done(k) {
                (from + to) / 2
            } else if t < self.done(k) + settle {
                to + 1
            } else {
                to
            };
        }
        y
    }

    fn pick_place(&self, k: usize) -> (PixelPoint, PixelPoint) {
        let w = f64::from(self.spec.size.width);
        let dx = ((k * 5) % 7) as f64 - 3.0;
        (
            PixelPoint::new(w / 2.0 + 0.5, f64::from(self.ys[k]) + 0.5),
            PixelPoint::new(w / 2.0 + 0.5 + dx, f64::from(self.ys[k + 1]) + 0.5),
        )
    }
}

/// A green table with a 3-pixel red rope across the middle half of row `rope_y`, and a faint
/// per-frame mark so no two frames are identical.
pub fn render_rgb(size: ImageSize, rope_y: u32, frame: u64) -> Vec<u8> {
    let (w, h) = (size.width, size.height);
    let mut rgb: Vec<u8> = Vec::with_capacity((w * h * 3) as usize);
    for y in 0..h {
        for x in 0..w {
            let on = y + 1 >= rope_y && y <= rope_y + 1 && x >= w / 4 && x < 3 * w / 4;
            rgb.extend_from_slice(if on { &[200, 25, 25] } else { &[40, 140, 40] });
        }
    }
    let i = ((frame as usize * 7919) % (w * h) as usize) * 3;
    rgb[i] = rgb[i].wrapping_add(1);
    rgb
}

fn colour_bytes(rgb: &[u8], size: ImageSize, enc: ColourEncoding, padding: u32) -> (u32, Vec<u8>) {
    let bpp = enc.bytes_per_pixel() as usize;
    let step = size.width as usize * bpp + padding as usize;
    let mut out = Vec::with_capacity(step * size.height as usize);
    for row in rgb.chunks_exact(size.width as usize * 3) {
        for px in row.chunks_exact(3) {
            match enc {
                ColourEncoding::Rgb8 => out.extend_from_slice(px),
                ColourEncoding::Bgr8 => out.extend_from_slice(&[px[2], px[1], px[0]]),
                ColourEncoding::Rgba8 => out.extend_from_slice(&[px[0], px[1], px[2], 255]),
                ColourEncoding::Bgra8 => out.extend_from_slice(&[px[2], px[1], px[0], 255]),
            }
        }
        out.resize(out.len() + padding as usize, 0xAB);
    }
    (step as u32, out)
}

/// The depth under the rope (a centimetre above a table a metre from the camera), with no return
/// at the image's first pixel.
fn depth_bytes(size: ImageSize, rope_y: u32, enc: DepthEncoding, padding: u32) -> (u32, Vec<u8>) {
    let (w, h) = (size.width, size.height);
    let bpp = enc.bytes_per_pixel() as usize;
    let step = w as usize * bpp + padding as usize;
    let mut out = Vec::with_capacity(step * h as usize);
    for y in 0..h {
        for x in 0..w {
            let on = y + 1 >= rope_y && y <= rope_y + 1 && x >= w / 4 && x < 3 * w / 4;
            let mm: u16 = if x == 0 && y == 0 {
                0
            } else if on {
                990
            } else {
                1000
            };
            match enc {
                DepthEncoding::Millimetres16 => out.extend_from_slice(&mm.to_le_bytes()),
                DepthEncoding::Metres32 => out.extend_from_slice(&(f32::from(mm) / 1000.0).to_le_bytes()),
            }
        }
        out.resize(out.len() + padding as usize, 0);
    }
    (step as u32, out)
}

fn image_msg(stamp_ns: i64, size: ImageSize, encoding: &str, step: u32, data: &[u8]) -> Vec<u8> {
    ImageMsg {
        stamp_ns,
        height: size.height,
        width: size.width,
        encoding,
        is_bigendian: false,
        step,
        data,
    }
    .encode("camera_color_optical_frame")
}

fn camera_info(stamp_ns: i64, size: ImageSize) -> Vec<u8> {
    let (fx, cx, cy) = (
        f64::from(size.width) * 0.96,
        f64::from(size.width) / 2.0,
        f64::from(size.height) / 2.0,
    );
    CameraInfoMsg {
        stamp_ns,
        height: size.height,
        width: size.width,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: [fx, 0.0, cx, 0.0, fx, cy, 0.0, 0.0, 1.0],
        p: [fx, 0.0, cx, 0.0, 0.0, fx, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    }
    .encode("camera_color_optical_frame")
}

/// A message to write: receive time, channel, bytes.
type Pending = (u64, u16, Vec<u8>);

/// Records a synthetic recording to `path`.
pub fn write_synthetic_bag(path: &Path, spec: &BagSpec) -> mcap::McapResult<BagSummary> {
    record(BagWriter::create(path, spec.chunk_bytes, spec.compression)?, spec)
}

/// Records the same synthetic recording as [`write_synthetic_bag`] into a bag folder `dir` split
/// as `ros2 bag record --max-bag-size <max_bag_bytes>` splits it: `<name>_0.mcap`, … and
/// `metadata.yaml`.
pub fn write_synthetic_bag_folder(
    dir: &Path,
    name: &str,
    max_bag_bytes: u64,
    spec: &BagSpec,
) -> mcap::McapResult<BagSummary> {
    let w = BagWriter::create_folder(dir, name, max_bag_bytes, spec.chunk_bytes, spec.compression)?;
    record(w, spec)
}

fn record(mut w: BagWriter, spec: &BagSpec) -> mcap::McapResult<BagSummary> {
    let tl = Timeline::new(spec);
    let colour_type = if spec.png { msgs::COMPRESSED_IMAGE } else { msgs::IMAGE };
    let colour = w.add_topic(COLOUR_TOPIC, colour_type)?;
    let depth = match spec.depth {
        Some(_) => Some(w.add_topic(DEPTH_TOPIC, msgs::IMAGE)?),
        None => None,
    };
    let info = match spec.camera_info {
        true => Some(w.add_topic(CAMERA_INFO_TOPIC, msgs::CAMERA_INFO)?),
        false => None,
    };
    let action_type = if spec.pose_array {
        msgs::POSE_ARRAY
    } else {
        msgs::STRING
    };
    let action = w.add_topic(ACTION_TOPIC, action_type)?;
    let calibration = ropeline_schemas::CameraCalibration::top_down(spec.size, spec.table_width_m)
        .map_err(|e| mcap::McapError::ConflictingSchemas(e.to_string()))?;
    let poses = |stamp_ns: i64, points: &[PixelPoint]| {
        let positions = points
            .iter()
            .map(|p| {
                let t = calibration.to_table(*p);
                [t.x, t.y, 0.0]
            })
            .collect();
        msgs::PoseArrayMsg { stamp_ns, positions }.encode("table")
    };
    let mut summary = BagSummary::default();
    let mut pending: Vec<Pending> = Vec::new();
    let frame_stamps: Vec<i64> = (0..)
        .map(|i| tl.t0 + i * tl.period)
        .take_while(|s| *s < tl.end())
        .collect();
    summary.frames = frame_stamps.len() as u64;
    let during = |k: u64, s: i64| {
        let k = k as usize;
        k < tl.starts.len() && s > tl.starts[k] + tl.period && s < tl.done(k)
    };
    let mut fault_used = [false; 2];
    for (i, &stamp) in frame_stamps.iter().enumerate() {
        let y = tl.rope_at(stamp);
        let rgb = render_rgb(spec.size, y, i as u64);
        let bad_encoding = spec
            .faults
            .iter()
            .any(|f| matches!(f, BagFault::UnknownEncoding(k) if during(*k, stamp)));
        let backwards = spec
            .faults
            .iter()
            .any(|f| matches!(f, BagFault::StampBackwards(k) if during(*k, stamp)));
        let mut written_stamp = stamp;
        if backwards && !std::mem::replace(&mut fault_used[1], true) {
            written_stamp = stamp - 3 * tl.period;
        }
        let (step, data) = colour_bytes(&rgb, spec.size, spec.colour, spec.row_padding);
        let encoding = if bad_encoding && !std::mem::replace(&mut fault_used[0], true) {
            "yuv422"
        } else {
            spec.colour.ros_name()
        };
        let receive = (stamp + LATENCY_NS) as u64;
        let cdr = if spec.png {
            let png = ropeline_vision::encode_png(spec.size, &rgb)
                .map_err(|e| mcap::McapError::ConflictingSchemas(e.to_string()))?;
            CompressedImageMsg {
                stamp_ns: written_stamp,
                format: "rgb8; png compressed rgb8",
                data: &png,
            }
            .encode("camera_color_optical_frame")
        } else {
            image_msg(written_stamp, spec.size, encoding, step, &data)
        };
        pending.push((receive, colour, cdr));
        if let (Some(ch), Some(enc)) = (depth, spec.depth) {
            let small = spec.faults.iter().any(
                |f| matches!(f, BagFault::DepthSize(k) if before_frame(&tl, *k as usize, &frame_stamps) == Some(i)),
            );
            let size = if small {
                ImageSize::new(spec.size.width / 2, spec.size.height / 2)
            } else {
                spec.size
            };
            let (step, data) = depth_bytes(size, y, enc, spec.row_padding);
            let name = if enc == DepthEncoding::Millimetres16 {
                "16UC1"
            } else {
                "32FC1"
            };
            pending.push((receive + 1_000_000, ch, image_msg(stamp, size, name, step, &data)));
        }
        if let Some(ch) = info {
            pending.push((receive + 500_000, ch, camera_info(stamp, spec.size)));
        }
    }
    let mut resets = 0u32;
    for k in 0..tl.starts.len() {
        // The PoseArray form has no reset message.
        if !spec.pose_array && spec.reset_every > 0 && k > 0 && (k as u64).is_multiple_of(spec.reset_every) {
            // Halfway through the rest before the action: the frames after it are the new episode's.
            let t = tl.starts[k] - (spec.idle_s * 0.5e9) as i64;
            let text = format!("{{\"phase\":\"reset\",\"stamp_ns\":{t}}}");
            pending.push(((t + 1_000_000) as u64, action, msgs::encode_string(&text)));
            resets += 1;
        }
        let (pick, place) = tl.pick_place(k);
        let (start, done) = (tl.starts[k], tl.done(k));
        let text = format!(
            "{{\"id\":{k},\"phase\":\"start\",\"pick\":[{},{}],\"place\":[{},{}],\"stamp_ns\":{start}}}",
            pick.x, pick.y, place.x, place.y
        );
        let cdr = match spec.pose_array {
            true => poses(start, &[pick, place]),
            false => msgs::encode_string(&text),
        };
        pending.push(((start + 1_000_000) as u64, action, cdr));
        let complete = !spec.faults.contains(&BagFault::NoDone(k as u64));
        if complete {
            let text = format!("{{\"id\":{k},\"phase\":\"done\",\"stamp_ns\":{done}}}");
            let cdr = match spec.pose_array {
                true => poses(done, &[]),
                false => msgs::encode_string(&text),
            };
            pending.push(((done + 1_000_000) as u64, action, cdr));
        }
        let b = before_frame(&tl, k, &frame_stamps).unwrap_or(0);
        let target = done + (spec.settle_s * 1e9) as i64;
        let a = frame_stamps.iter().position(|s| *s >= target).unwrap_or(0);
        let hash = |i: usize| *blake3::hash(&render_rgb(spec.size, tl.rope_at(frame_stamps[i]), i as u64)).as_bytes();
        summary.actions.push(WrittenAction {
            id: k as u64,
            pick,
            place,
            start_ns: start,
            done_ns: done,
            complete,
            episode: resets,
            before_stamp_ns: frame_stamps[b],
            after_stamp_ns: frame_stamps[a],
            before_rgb: hash(b),
            after_rgb: hash(a),
            before_has_depth: spec.depth.is_some() && !spec.faults.contains(&BagFault::DepthSize(k as u64)),
        });
    }
    summary.resets = u64::from(resets);
    pending.sort_by_key(|p| p.0);
    for (t, ch, data) in pending {
        w.write(ch, t, &data)?;
    }
    w.finish()?;
    Ok(summary)
}

/// The index of the last frame stamped before action `k` starts.
fn before_frame(tl: &Timeline, k: usize, stamps: &[i64]) -> Option<usize> {
    let start = *tl.starts.get(k)?;
    stamps.iter().rposition(|s| *s < start)
}
