//! Synthetic ropeline logs for tests and benchmarks: a red rope on a green table that moves with
//! every action, logged the way the collector logs (metadata, frames with their ids as MCAP
//! sequences, requests, results, resets), with optional faults injected.

use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use ropeline_schemas::bus::{
    ActionRequest, ActionResult, CameraImage, JsonMessage, LogMetadata, MCAP_METADATA_NAME, MCAP_PROFILE, McapTopic,
    ResetRequest, ResetResult,
};
use ropeline_schemas::{CameraCalibration, ImageSize, PixelPoint, Source};

/// Faults a synthetic log can carry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// Messages on a topic ingest does not know.
    ForeignTopic,
    /// Action `n`'s request has NaN in its pick point.
    NanAction(u64),
    /// Action `n`'s after frame is the wrong size.
    WrongSizeFrame(u64),
    /// Action `n`'s result names frames that were never logged.
    ResultWithoutFrames(u64),
    /// Action `n`'s request is logged with a time before the previous message.
    OutOfOrder(u64),
    /// A second `/robot/state` channel whose schema ingest does not know, with one message.
    UnknownSchema,
    /// The robot restarts just before action `n`: its camera sequence starts again at 0.
    CameraRestart(u64),
    /// The length field of the `n`-th chunk record (0-based, in file order) is overwritten with
    /// the given length (the rest of the file is intact, summary included).
    ChunkLength(usize, u64),
    /// The `n`-th chunk's CRC field is flipped: the chunk fails its check and is lost whole.
    ChunkCrc(usize),
    /// The length field of the first record after the `n`-th chunk (a message index) is
    /// overwritten with the given length.
    AfterChunkLength(usize, u64),
    /// Action `n`'s grasp slipped: its result says `slipped: true` (not damage; a quality flag).
    Slipped(u64),
    /// Action `n`'s result is logged as robots did before `slipped` existed, without the field.
    ResultWithoutSlipped(u64),
    /// The log is a file that a collector which did not repeat the shared frame rotated into:
    /// the first action's before frame lies in the previous file, so it is not written here.
    RotatedWithoutSharedFrame,
}

/// What to write.
#[derive(Debug, Clone)]
pub struct SynthSpec {
    pub size: ImageSize,
    pub actions: u64,
    pub reset_every: u64,
    /// Periodic frames logged while each action runs (not used by any transition).
    pub frames_during_action: u32,
    pub depth: bool,
    pub chunk_bytes: u64,
    pub compression: Option<mcap::Compression>,
    pub faults: Vec<Fault>,
    pub seed: u64,
}

impl Default for SynthSpec {
    fn default() -> Self {
        Self {
            size: ImageSize::new(64, 64),
            actions: 20,
            reset_every: 8,
            frames_during_action: 2,
            depth: false,
            chunk_bytes: 256 << 10,
            compression: Some(mcap::Compression::Lz4),
            faults: Vec::new(),
            seed: 0,
        }
    }
}

/// What was written, to check ingest against.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SynthSummary {
    pub actions: u64,
    pub resets: u64,
    pub frames: u64,
}

struct W {
    writer: mcap::Writer<BufWriter<File>>,
    channels: std::collections::HashMap<&'static str, u16>,
    seq: u32,
    t: u64,
    size: ImageSize,
    depth: bool,
}

const STEP_NS: u64 = 1_000_000_000;

/// Writes a synthetic log to `path`.
pub fn write_synthetic_log(path: &Path, spec: &SynthSpec) -> Result<SynthSummary, mcap::McapError> {
    let file = File::create(path)?;
    let options = mcap::WriteOptions::new()
        .profile(MCAP_PROFILE)
        .compression(spec.compression)
        .chunk_size(Some(spec.chunk_bytes));
    let mut writer = options.create(BufWriter::new(file))?;
    let calibration =
        CameraCalibration::top_down(spec.size, 1.0).map_err(|e| mcap::McapError::ConflictingSchemas(e.to_string()))?;
    let metadata = LogMetadata {
        robot: "synth".into(),
        rope: "red".into(),
        table: "green".into(),
        robot_seed: spec.seed,
        collector_seed: spec.seed,
        software_version: "synth".into(),
        bus_version: 1,
        calibration,
        round: 0,
    };
    writer.write_metadata(&mcap::records::Metadata {
        name: MCAP_METADATA_NAME.into(),
        metadata: metadata.to_map(),
    })?;
    let mut w = W {
        writer,
        channels: Default::default(),
        seq: 0,
        t: 1_472_688_000_000_000_000,
        size: spec.size,
        depth: spec.depth,
    };
    for topic in McapTopic::ALL {
        w.add(topic.name(), topic.schema())?;
    }
    if spec.faults.contains(&Fault::ForeignTopic) {
        w.add("/foreign/lidar", ("foreign.Lidar", "jsonschema", "{}", "json"))?;
    }
    if spec.faults.contains(&Fault::UnknownSchema) {
        w.add("/robot/state#other", ("other.RobotState", "jsonschema", "{}", "json"))?;
        let header = mcap::records::MessageHeader {
            channel_id: w.channels.get("/robot/state#other").copied().unwrap_or(0),
            sequence: 0,
            log_time: w.t,
            publish_time: w.t,
        };
        w.writer.write_to_known_channel(&header, b"{}")?;
    }
    let mut summary = SynthSummary::default();
    let mut rope_y = spec.size.height / 2;
    let mut last = if spec.faults.contains(&Fault::RotatedWithoutSharedFrame) {
        w.frame_of_the_previous_file()
    } else {
        w.frame(rope_y, None)?
    };
    let mut since_reset = 0;
    let mut reset_id = 0;
    for id in 0..spec.actions {
        if since_reset >= spec.reset_every {
            rope_y = spec.size.height / 2;
            last = w.reset(reset_id, last, rope_y)?;
            reset_id += 1;
            summary.resets += 1;
            since_reset = 0;
        }
        let next_y = 4 + (rope_y + 3 + (id as u32 * 7 + spec.seed as u32) % 5) % (spec.size.height - 8);
        if spec.faults.contains(&Fault::CameraRestart(id)) {
            w.seq = 0;
            last = w.frame(rope_y, None)?;
        }
        last = w.action(id, last, rope_y, next_y, spec)?;
        rope_y = next_y;
        since_reset += 1;
        summary.actions += 1;
        if spec.faults.contains(&Fault::ForeignTopic) {
            w.raw("/foreign/lidar", w.t, b"{\"points\":[]}")?;
        }
    }
    summary.frames = u64::from(w.seq);
    w.writer.finish()?;
    drop(w);
    damage_bytes(path, &spec.faults)?;
    Ok(summary)
}

/// The data section's records of an MCAP file: (offset, opcode, body length), up to the footer.
pub fn records(path: &Path) -> std::io::Result<Vec<(u64, u8, u64)>> {
    let bytes = std::fs::read(path)?;
    let mut out = Vec::new();
    let mut at = 8usize;
    while let Some(head) = bytes.get(at..at + 9) {
        let opcode = head[0];
        let len = u64::from_le_bytes(head[1..9].try_into().unwrap_or_default());
        out.push((at as u64, opcode, len));
        if opcode == mcap::records::op::FOOTER {
            break;
        }
        at = match usize::try_from(len).ok().and_then(|n| (at + 9).checked_add(n)) {
            Some(next) => next,
            None => break,
        };
    }
    Ok(out)
}

/// Applies the faults that damage the written bytes.
fn damage_bytes(path: &Path, faults: &[Fault]) -> std::io::Result<()> {
    let records = records(path)?;
    let chunks: Vec<u64> = records
        .iter()
        .filter(|r| r.1 == mcap::records::op::CHUNK)
        .map(|r| r.0)
        .collect();
    let mut bytes = None;
    let missing = |n: usize| std::io::Error::other(format!("the log has no chunk {n} to damage"));
    for fault in faults {
        let (at, patch): (u64, Vec<u8>) = match *fault {
            Fault::ChunkLength(n, len) => (
                *chunks.get(n).ok_or_else(|| missing(n))? + 1,
                len.to_le_bytes().to_vec(),
            ),
            // Chunk body: start time, end time, uncompressed size (8 bytes each), then the CRC.
            Fault::ChunkCrc(n) => (*chunks.get(n).ok_or_else(|| missing(n))? + 9 + 24, vec![0x5a]),
            Fault::AfterChunkLength(n, len) => {
                let chunk = *chunks.get(n).ok_or_else(|| missing(n))?;
                let next = records.iter().find(|r| r.0 > chunk).ok_or_else(|| missing(n))?;
                (next.0 + 1, len.to_le_bytes().to_vec())
            }
            _ => continue,
        };
        let bytes = match &mut bytes {
            Some(b) => b,
            None => bytes.insert(std::fs::read(path)?),
        };
        for (i, p) in patch.iter().enumerate() {
            if let Some(b) = bytes.get_mut(at as usize + i) {
                if matches!(fault, Fault::ChunkCrc(_)) {
                    *b ^= p;
                } else {
                    *b = *p;
                }
            }
        }
    }
    match bytes {
        Some(b) => std::fs::write(path, b),
        None => Ok(()),
    }
}

impl W {
    fn add(&mut self, key: &'static str, schema: (&str, &str, &str, &str)) -> Result<(), mcap::McapError> {
        let (name, enc, text, msg_enc) = schema;
        let topic = key.split('#').next().unwrap_or(key);
        let sid = self.writer.add_schema(name, enc, text.as_bytes())?;
        let cid = self.writer.add_channel(sid, topic, msg_enc, &Default::default())?;
        self.channels.insert(key, cid);
        Ok(())
    }

    fn raw(&mut self, topic: &str, t: u64, data: &[u8]) -> Result<(), mcap::McapError> {
        self.raw_seq(topic, 0, t, data)
    }

    fn raw_seq(&mut self, topic: &str, sequence: u32, t: u64, data: &[u8]) -> Result<(), mcap::McapError> {
        let channel_id = self.channels.get(topic).copied().unwrap_or(0);
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence,
            log_time: t,
            publish_time: t,
        };
        self.writer.write_to_known_channel(&header, data)
    }

    /// Logs one frame showing the rope at row `rope_y` (or an image of `size`); returns its id.
    /// A frame id taken before this file began: counted, not written.
    fn frame_of_the_previous_file(&mut self) -> u32 {
        self.t += STEP_NS;
        self.seq += 1;
        self.seq - 1
    }

    fn frame(&mut self, rope_y: u32, size: Option<ImageSize>) -> Result<u32, mcap::McapError> {
        self.t += STEP_NS;
        let size = size.unwrap_or(self.size);
        let seq = self.seq;
        self.seq += 1;
        let rgb = render(size, rope_y, seq);
        let img = CameraImage::rgb(self.t as i64, size, rgb);
        self.raw_seq(McapTopic::Rgb.name(), seq, self.t, &img.to_cdr())?;
        if self.depth {
            let depth = vec![1.0f32; size.pixel_count() as usize];
            let d = CameraImage::depth(self.t as i64, size, &depth);
            self.raw_seq(McapTopic::Depth.name(), seq, self.t, &d.to_cdr())?;
        }
        Ok(seq)
    }

    fn action(&mut self, id: u64, before: u32, y: u32, next_y: u32, spec: &SynthSpec) -> Result<u32, mcap::McapError> {
        let pick = PixelPoint::new(f64::from(spec.size.width) / 2.0 + 0.5, f64::from(y) + 0.5);
        let request = ActionRequest {
            action_id: id,
            pick,
            theta_rad: 1.0 + (id % 5) as f64,
            length_m: 0.02 + 0.01 * (id % 10) as f64,
            source: Source::Random,
        };
        let mut json = request.to_json();
        if spec.faults.contains(&Fault::NanAction(id)) {
            json = String::from_utf8_lossy(&json)
                .replacen("\"x\":", "\"x\":NaN,\"_\":", 1)
                .into_bytes();
        }
        let t_req = if spec.faults.contains(&Fault::OutOfOrder(id)) {
            self.t - 5 * STEP_NS
        } else {
            self.t
        };
        self.raw(McapTopic::ActionRequest.name(), t_req, &json)?;
        let started = self.t + 1;
        for _ in 0..spec.frames_during_action {
            self.frame(y, None)?;
        }
        self.t += STEP_NS;
        let settled = self.t;
        let bad_size = spec
            .faults
            .contains(&Fault::WrongSizeFrame(id))
            .then(|| ImageSize::new(spec.size.width / 2, spec.size.height / 2));
        let after = self.seq;
        let (fb, fa) = if spec.faults.contains(&Fault::ResultWithoutFrames(id)) {
            (1_000_000, 1_000_001)
        } else {
            (before, after)
        };
        let result = ActionResult {
            action_id: id,
            ok: true,
            error: None,
            grasped: true,
            grasped_segment: Some(3),
            settled: true,
            started_at_ns: started as i64,
            settled_at_ns: settled as i64,
            frame_before: u64::from(fb),
            frame_after: u64::from(fa),
            physics_steps: 100,
            slipped: spec.faults.contains(&Fault::Slipped(id)),
        };
        let json = if spec.faults.contains(&Fault::ResultWithoutSlipped(id)) {
            without_slipped(&result)
        } else {
            result.to_json()
        };
        self.raw(McapTopic::ActionResult.name(), settled, &json)?;
        self.frame(next_y, bad_size)
    }

    fn reset(&mut self, reset_id: u64, before: u32, y: u32) -> Result<u32, mcap::McapError> {
        let req = ResetRequest {
            reset_id,
            reason: "every_n_actions".into(),
            rope_state: None,
        };
        self.raw(McapTopic::ResetRequest.name(), self.t, &req.to_json())?;
        self.t += STEP_NS;
        let res = ResetResult {
            reset_id,
            started_at_ns: self.t as i64,
            settled_at_ns: self.t as i64,
            frame_before: u64::from(before),
            frame_after: u64::from(self.seq),
            physics_steps: 10,
        };
        self.raw(McapTopic::ResetResult.name(), self.t, &res.to_json())?;
        self.frame(y, None)
    }
}

/// An action result as JSON without its `slipped` field, as logs written before it carry them.
fn without_slipped(result: &ActionResult) -> Vec<u8> {
    let mut value = serde_json::to_value(result).unwrap_or_default();
    if let Some(fields) = value.as_object_mut() {
        fields.remove("slipped");
    }
    serde_json::to_vec(&value).unwrap_or_else(|_| result.to_json())
}

/// A green table with a 3-pixel red rope across the middle half of row `rope_y`, and a faint
/// per-frame noise pixel so no two frames are byte-identical.
fn render(size: ImageSize, rope_y: u32, seq: u32) -> Vec<u8> {
    let (w, h) = (size.width, size.height);
    let mut rgb: Vec<u8> = Vec::with_capacity((w * h * 3) as usize);
    for y in 0..h {
        for x in 0..w {
            let on = y + 1 >= rope_y && y <= rope_y + 1 && x >= w / 4 && x < 3 * w / 4;
            rgb.extend_from_slice(if on { &[200, 25, 25] } else { &[40, 140, 40] });
        }
    }
    let i = ((seq as usize * 7919) % (w * h) as usize) * 3;
    if let Some(p) = rgb.get_mut(i) {
        *p = p.wrapping_add(1);
    }
    rgb
}

/// Where a log's records and messages are, read back from an intact file: what a damaged copy
/// may lose is defined by it (a damaged chunk may cost the actions whose messages it holds).
#[derive(Debug, Clone, Default)]
pub struct LogLayout {
    /// Every record of the file up to the footer: (offset, opcode, body length).
    pub records: Vec<(u64, u8, u64)>,
    /// For each action id, the chunk offsets holding its request, result, before and after frame.
    pub action_chunks: std::collections::BTreeMap<u64, std::collections::BTreeSet<u64>>,
}

impl LogLayout {
    /// Reads the layout of an intact synthetic log (frame ids are unique: no camera restart).
    pub fn of(path: &Path) -> std::io::Result<Self> {
        let mut topics = std::collections::HashMap::new();
        let mut frames = std::collections::HashMap::new();
        let mut parts: std::collections::BTreeMap<u64, Vec<Part>> = Default::default();
        let limits = crate::reader::ReadLimits {
            max_record_bytes: 256 << 20,
        };
        crate::reader::read_log(path, limits, &mut |event| match event {
            crate::reader::LogEvent::Channel { channel, .. } => {
                topics.insert(channel.id, McapTopic::from_name(&channel.topic));
            }
            crate::reader::LogEvent::Message { offset, header, data } => {
                match topics.get(&header.channel_id).copied().flatten() {
                    Some(McapTopic::Rgb) => {
                        frames.insert(u64::from(header.sequence), offset);
                    }
                    Some(McapTopic::ActionRequest) => {
                        if let Ok(r) = ActionRequest::from_json(&data) {
                            parts.entry(r.action_id).or_default().push(Part::Chunk(offset));
                        }
                    }
                    Some(McapTopic::ActionResult) => {
                        if let Ok(r) = ActionResult::from_json(&data) {
                            let p = parts.entry(r.action_id).or_default();
                            p.extend([
                                Part::Chunk(offset),
                                Part::Frame(r.frame_before),
                                Part::Frame(r.frame_after),
                            ]);
                        }
                    }
                    _ => {}
                }
            }
            _ => {}
        })
        .map_err(|e| std::io::Error::other(e.to_string()))?;
        let action_chunks = parts
            .into_iter()
            .map(|(id, ps)| {
                let chunks = ps
                    .into_iter()
                    .filter_map(|p| match p {
                        Part::Chunk(c) => Some(c),
                        Part::Frame(f) => frames.get(&f).copied(),
                    })
                    .collect();
                (id, chunks)
            })
            .collect();
        Ok(Self {
            records: records(path)?,
            action_chunks,
        })
    }

    /// The record holding byte `at` of the file: (offset, opcode, body length).
    pub fn record_at(&self, at: u64) -> Option<(u64, u8, u64)> {
        self.records
            .iter()
            .copied()
            .find(|&(o, _, len)| at >= o && at < o.saturating_add(9).saturating_add(len))
    }

    /// The actions a copy damaged at byte `at` may lose: those with a message in the chunk holding
    /// that byte (none when the byte is in no chunk).
    pub fn may_lose(&self, at: u64) -> std::collections::BTreeSet<u64> {
        let chunk = self
            .record_at(at)
            .filter(|r| r.1 == mcap::records::op::CHUNK)
            .map(|r| r.0);
        self.actions_in(|c| Some(c) == chunk)
    }

    /// The actions every message of which lies in a chunk that ends at or before byte `len`: what a
    /// copy truncated to `len` bytes must keep.
    pub fn kept_by_prefix(&self, len: u64) -> std::collections::BTreeSet<u64> {
        let ends: std::collections::HashMap<u64, u64> = self
            .records
            .iter()
            .filter(|r| r.1 == mcap::records::op::CHUNK)
            .map(|&(o, _, n)| (o, o + 9 + n))
            .collect();
        self.action_chunks
            .iter()
            .filter(|(_, cs)| cs.iter().all(|c| ends.get(c).is_some_and(|&end| end <= len)))
            .map(|(&id, _)| id)
            .collect()
    }

    fn actions_in(&self, hit: impl Fn(u64) -> bool) -> std::collections::BTreeSet<u64> {
        self.action_chunks
            .iter()
            .filter(|(_, cs)| cs.iter().any(|&c| hit(c)))
            .map(|(&id, _)| id)
            .collect()
    }
}

enum Part {
    Chunk(u64),
    Frame(u64),
}
