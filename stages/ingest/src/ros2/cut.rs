//! Cutting one rosbag2 recording into episodes, transitions and frames, by `header.stamp`.
//!
//! The before frame of an action is the last colour frame stamped before it started; the after
//! frame the first stamped at least `settle_s` after it was done. Frames during an action belong
//! to no transition. Only a few recent frames are kept (as slices of the chunks they were read
//! from, undecoded) plus the frames an open action holds, so memory does not grow with the
//! recording. A transition is cut once a frame stamped after its after frame arrives (a frame that
//! arrives late but is stamped earlier could still be the first after the settle time), or at the
//! end of the recording. Depth images join the colour frame stamped within `depth_tolerance_s`.

use std::collections::{BTreeMap, HashMap, HashSet, VecDeque};

use bytes::Bytes;
use ropeline_schemas::{Action, CameraCalibration, ImageSize, Source};

use super::action::{self, ActionMsg, Motion, Phase};
use super::config::Ros2Config;
use super::image::{self, ColourEncoding, DepthEncoding, ImageError};
use super::msgs::{self, CameraInfoMsg, CompressedImageMsg, ImageMsg};
use super::rows::{Cut, Episode, Part, Pinned, Raw, Recording};
use crate::config::IngestConfig;
use crate::cut::Rows;
use crate::reader::LogEvent;
use crate::report::{DamageKind, FileReport, FileStatus};

/// Recent colour frames kept to find an action's before frame among (frames arrive in receive
/// order, which can differ from stamp order by a frame or two).
const RECENT_FRAMES: usize = 8;
/// Recent depth images kept to match a colour frame to.
const RECENT_DEPTH: usize = 8;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Role {
    Rgb,
    Depth,
    CameraInfo,
    Action,
}

impl Role {
    const ALL: [Role; 4] = [Role::Rgb, Role::Depth, Role::CameraInfo, Role::Action];

    fn key(self) -> &'static str {
        match self {
            Role::Rgb => "rgb_topic",
            Role::Depth => "depth_topic",
            Role::CameraInfo => "camera_info_topic",
            Role::Action => "action_topic",
        }
    }

    fn topic(self, c: &Ros2Config) -> &str {
        match self {
            Role::Rgb => &c.rgb_topic,
            Role::Depth => &c.depth_topic,
            Role::CameraInfo => &c.camera_info_topic,
            Role::Action => &c.action_topic,
        }
    }

    fn types(self) -> &'static [&'static str] {
        match self {
            Role::Rgb => &[msgs::IMAGE, msgs::COMPRESSED_IMAGE],
            Role::Depth => &[msgs::IMAGE],
            Role::CameraInfo => &[msgs::CAMERA_INFO],
            Role::Action => &[msgs::STRING, msgs::POSE_ARRAY],
        }
    }
}

struct RawDepth {
    stamp_ns: i64,
    cdr: Bytes,
}

/// An action that started and is not done yet.
struct Open {
    id: u64,
    start_ns: i64,
    /// The split file and offset of its start message.
    part: usize,
    offset: u64,
    motion: Option<Motion>,
    source: Option<Source>,
    before: Option<(u64, i64)>,
}

/// A done action waiting for its after frame.
struct Waiting {
    id: u64,
    start_ns: i64,
    done_ns: i64,
    start_part: usize,
    done_part: usize,
    start_offset: u64,
    done_offset: u64,
    action: Action,
    source: Source,
    before: u64,
    target_ns: i64,
    /// The after frame chosen so far: (index, stamp).
    after: Option<(u64, i64)>,
}

/// The state of cutting one recording.
pub struct Ros2Cutter<'c> {
    rec: Recording<'c>,
    schemas: HashMap<u16, (String, String)>,
    channels: HashMap<u16, Option<Role>>,
    /// Topics of the channels no role reads, by channel id.
    unread: HashMap<u16, String>,
    /// Every channel's topic and type, for the notes that say what to set.
    topics: BTreeMap<String, String>,
    roles_seen: HashSet<&'static str>,
    info_checked: bool,
    /// The colour topic is `sensor_msgs/msg/CompressedImage`.
    rgb_compressed: bool,
    /// The action topic is `geometry_msgs/msg/PoseArray`.
    action_poses: bool,
    rgb_index: u64,
    last_rgb_stamp: Option<i64>,
    last_action_stamp: Option<i64>,
    recent: VecDeque<Raw>,
    depth_recent: VecDeque<RawDepth>,
    open: Option<Open>,
    waiting: Vec<Waiting>,
    next_action_id: u64,
    done_ids: HashSet<u64>,
    closed: Vec<Episode>,
}

impl<'c> Ros2Cutter<'c> {
    /// The cutter of a recording in one file; `hash` is the file's.
    pub fn new(config: &'c IngestConfig, hash: String, file_name: String, report: FileReport) -> Self {
        let part = Part {
            name: file_name.clone(),
            hash: hash.clone(),
        };
        Self::new_split(config, hash, file_name, report, vec![part], false)
    }

    /// The cutter of a recording split over `parts` (a bag folder's files, in order), read one
    /// after the other ([`Ros2Cutter::begin_part`]); `hash` is the recording's identity and
    /// `name` its folder's name, and `named_parts` puts each file's name on its problems.
    pub fn new_split(
        config: &'c IngestConfig,
        hash: String,
        name: String,
        report: FileReport,
        parts: Vec<Part>,
        named_parts: bool,
    ) -> Self {
        Self {
            rec: Recording::new(config, hash, name, report, parts, named_parts),
            schemas: HashMap::new(),
            channels: HashMap::new(),
            unread: HashMap::new(),
            topics: BTreeMap::new(),
            roles_seen: HashSet::new(),
            info_checked: false,
            rgb_compressed: false,
            action_poses: false,
            rgb_index: 0,
            last_rgb_stamp: None,
            last_action_stamp: None,
            recent: VecDeque::new(),
            depth_recent: VecDeque::new(),
            open: None,
            waiting: Vec::new(),
            next_action_id: 0,
            done_ids: HashSet::new(),
            closed: Vec::new(),
        }
    }

    /// The `[ingest.ros2]` it cuts by.
    pub fn config(&self) -> &'c Ros2Config {
        self.rec.ros
    }

    /// The counts so far (for progress).
    pub fn report(&self) -> &FileReport {
        &self.rec.report
    }

    pub fn round(&self) -> u32 {
        self.rec.ros.round
    }

    /// A problem at `offset` of the file being read.
    fn damage(&mut self, offset: u64, kind: DamageKind, message: String) {
        self.rec.damage(offset, kind, message);
    }

    /// A problem at `offset` of split file `part`.
    fn damage_at(&mut self, part: usize, offset: u64, kind: DamageKind, message: String) {
        self.rec.damage_at(part, offset, kind, message);
    }

    /// The next split file begins: schema and channel ids are its own, while the frames, the
    /// actions and the episode under way carry over from the file before.
    pub fn begin_part(&mut self, part: usize) {
        self.rec.part = part;
        self.schemas.clear();
        self.channels.clear();
        self.unread.clear();
    }

    fn calibration(&self) -> Option<&CameraCalibration> {
        self.rec.calibration()
    }

    fn configured(&self) -> bool {
        self.rec.ros.unset_keys().is_empty()
    }

    pub fn on_event(&mut self, event: LogEvent) {
        match event {
            LogEvent::Schema { id, name, encoding } => {
                self.schemas.insert(id, (name, encoding));
            }
            LogEvent::Channel { offset, channel } => self.on_channel(offset, &channel),
            LogEvent::Message { offset, header, data } => self.on_message(offset, &header, data),
            LogEvent::Damage(d) => self.rec.add_damage(d),
            LogEvent::Metadata { .. } => {}
            LogEvent::Unread { channel, log_times, .. } => self.on_unread(channel, &log_times),
        }
    }

    fn on_channel(&mut self, offset: u64, c: &mcap::records::Channel) {
        if self.channels.contains_key(&c.id) {
            return;
        }
        let (type_name, encoding) = self
            .schemas
            .get(&c.schema_id)
            .cloned()
            .unwrap_or_else(|| (String::new(), String::new()));
        self.topics.insert(c.topic.clone(), type_name.clone());
        let role = Role::ALL
            .into_iter()
            .find(|r| self.configured() && !r.topic(self.rec.ros).is_empty() && r.topic(self.rec.ros) == c.topic);
        let Some(role) = role else {
            self.channels.insert(c.id, None);
            self.unread.insert(c.id, c.topic.clone());
            self.rec.report.foreign_topics.entry(c.topic.clone()).or_insert(0);
            return;
        };
        let problem = if !role.types().contains(&type_name.as_str()) {
            Some(format!(
                "topic {} has type {:?}, but [ingest.ros2] {} needs {}: point {} at a topic of that type",
                c.topic,
                type_name,
                role.key(),
                role.types().join(" or "),
                role.key()
            ))
        } else if encoding == "ros2idl" {
            Some(format!(
                "topic {} ({type_name}) has a ros2idl schema: ingest reads ros2msg schemas only; record with a rosbag2 that writes .msg definitions, or convert the bag (`ros2 bag convert`)",
                c.topic
            ))
        } else if encoding != "ros2msg" || c.message_encoding != "cdr" {
            Some(format!(
                "topic {} has schema encoding {encoding:?} and message encoding {:?}: ingest reads rosbag2's ros2msg schemas with cdr messages",
                c.topic, c.message_encoding
            ))
        } else {
            None
        };
        match problem {
            Some(msg) => {
                self.damage(
                    offset,
                    DamageKind::UnknownSchema,
                    format!("{msg}; its messages are not read"),
                );
                self.channels.insert(c.id, None);
            }
            None => {
                match role {
                    Role::Rgb => self.rgb_compressed = type_name == msgs::COMPRESSED_IMAGE,
                    Role::Action => self.action_poses = type_name == msgs::POSE_ARRAY,
                    _ => {}
                }
                self.roles_seen.insert(role.key());
                self.channels.insert(c.id, Some(role));
            }
        }
    }

    /// Messages of a chunk that holds no frame ingest keeps, passed over: counted, and its colour
    /// frames counted as not copied.
    fn on_unread(&mut self, channel: u16, log_times: &[u64]) {
        let n = log_times.len() as u64;
        self.rec.report.counts.messages += n;
        match self.channels.get(&channel) {
            Some(Some(role)) => {
                if let (Some(first), Some(last)) = (log_times.iter().min(), log_times.iter().max()) {
                    self.rec.episode.spans(*first, *last);
                }
                // Frame ids count every colour message, read or not, so they do not depend on
                // which chunks were read.
                if *role == Role::Rgb {
                    self.rec.episode.frames += n;
                    self.rgb_index += n;
                }
            }
            Some(None) => {
                if let Some(topic) = self.unread.get(&channel)
                    && let Some(count) = self.rec.report.foreign_topics.get_mut(topic)
                {
                    *count += n;
                }
            }
            None => {}
        }
    }

    fn on_message(&mut self, offset: u64, h: &mcap::records::MessageHeader, data: Bytes) {
        self.rec.report.counts.messages += 1;
        let role = match self.channels.get(&h.channel_id) {
            Some(Some(role)) => *role,
            Some(None) => {
                if let Some(topic) = self.unread.get(&h.channel_id)
                    && let Some(n) = self.rec.report.foreign_topics.get_mut(topic)
                {
                    *n += 1;
                }
                return;
            }
            None => {
                let msg = format!("message on channel {} that was never declared; skipped", h.channel_id);
                return self.damage(offset, DamageKind::BadMessage, msg);
            }
        };
        self.rec.episode.spans(h.log_time, h.log_time);
        match role {
            Role::Rgb => self.on_rgb(offset, data),
            Role::Depth => self.on_depth(offset, data),
            Role::CameraInfo => self.on_camera_info(offset, &data),
            Role::Action => self.on_action(offset, h.log_time, &data),
        }
    }

    fn on_rgb(&mut self, offset: u64, cdr: Bytes) {
        if self.rgb_compressed {
            return self.on_compressed_rgb(offset, cdr);
        }
        let ros = self.rec.ros;
        let topic = &ros.rgb_topic;
        let (stamp_ns, size) = match ImageMsg::decode(&cdr) {
            Ok(m) if ColourEncoding::from_ros(m.encoding).is_none() => {
                let e = ImageError::UnknownColour(m.encoding.into());
                let msg = format!("frame {} on {topic}: {e}; the frame is not used", self.rgb_index);
                self.rgb_index += 1;
                return self.damage(offset, DamageKind::BadMessage, msg);
            }
            Ok(m) => (m.stamp_ns, ImageSize::new(m.width, m.height)),
            Err(e) => {
                let msg = format!(
                    "frame {} on {topic} is not a sensor_msgs/msg/Image: {e}; the frame is not used",
                    self.rgb_index
                );
                self.rgb_index += 1;
                return self.damage(offset, DamageKind::BadMessage, msg);
            }
        };
        self.take_frame(offset, stamp_ns, size, cdr);
    }

    /// A compressed colour frame: only the first is decoded here (for the recording's frame size);
    /// the others are decoded if a transition uses them, and checked against that size then.
    fn on_compressed_rgb(&mut self, offset: u64, cdr: Bytes) {
        let ros = self.rec.ros;
        let topic = &ros.rgb_topic;
        let decoded =
            CompressedImageMsg::decode(&cdr).map_err(|e| format!("is not a sensor_msgs/msg/CompressedImage: {e}"));
        let size = match (&decoded, self.calibration()) {
            (Ok(_), Some(c)) => Ok(c.image),
            (Ok(m), None) => image::compressed_to_rgb8(m)
                .map(|(size, _)| size)
                .map_err(|e| e.to_string()),
            (Err(e), _) => Err(e.clone()),
        };
        match (decoded.map(|m| m.stamp_ns), size) {
            (Ok(stamp_ns), Ok(size)) => self.take_frame(offset, stamp_ns, size, cdr),
            (Err(e), _) | (_, Err(e)) => {
                let msg = format!("frame {} on {topic} {e}; the frame is not used", self.rgb_index);
                self.rgb_index += 1;
                self.damage(offset, DamageKind::BadMessage, msg);
            }
        }
    }

    /// A decodable colour frame of `size` stamped `stamp_ns`: checked against the recording's
    /// size and the stamp before it, then offered to the actions and kept among the recent ones.
    fn take_frame(&mut self, offset: u64, stamp_ns: i64, size: ImageSize, cdr: Bytes) {
        let topic = self.rec.ros.rgb_topic.clone();
        let index = self.rgb_index;
        self.rgb_index += 1;
        let Some(calibration) = self.calibration_for(offset, size) else {
            return;
        };
        if calibration.image != size {
            let msg = format!(
                "frame {index} on {topic} is {size}, but the recording's colour frames are {}: the frame is not used",
                calibration.image
            );
            return self.damage(offset, DamageKind::WrongImageSize, msg);
        }
        if let Some(last) = self.last_rgb_stamp
            && stamp_ns < last
        {
            let msg = format!(
                "frame {index} on {topic} is stamped {stamp_ns} ns, before the previous frame's {last} ns: its header.stamp goes backwards (a camera driver restarted, or nodes on different clocks: check use_sim_time); the frame is not used"
            );
            return self.damage(offset, DamageKind::OutOfOrder, msg);
        }
        self.last_rgb_stamp = Some(stamp_ns);
        self.rec.episode.frames += 1;
        let raw = Raw {
            index,
            part: self.rec.part,
            offset,
            stamp_ns,
            episode: self.rec.episode.index,
            compressed: self.rgb_compressed,
            cdr,
        };
        self.offer_frame(&raw);
        self.recent.push_back(raw);
        if self.recent.len() > RECENT_FRAMES {
            self.recent.pop_front();
        }
    }

    /// The calibration of the recording, made from `[ingest.ros2] table_to_image` and the size of
    /// the first colour frame.
    fn calibration_for(&mut self, offset: u64, size: ImageSize) -> Option<CameraCalibration> {
        if self.rec.calibration.is_none() {
            let made = CameraCalibration::from_homography(size, self.rec.ros.table_to_image)
                .map_err(|e| format!("[ingest.ros2] table_to_image: {e}"));
            if let Err(e) = &made {
                let msg = format!("{e}; no transition can be cut without the table calibration");
                self.damage(offset, DamageKind::BadMetadata, msg);
            }
            self.rec.calibration = Some(made);
            self.check_camera_info(offset);
        }
        self.calibration().cloned()
    }

    /// A new colour frame may be an open action's before frame (stamped before its start, later
    /// than the one found so far), or a waiting action's after frame.
    fn offer_frame(&mut self, raw: &Raw) {
        let mut pin = false;
        if let Some(open) = &mut self.open
            && raw.stamp_ns < open.start_ns
            && open.before.is_none_or(|(_, s)| raw.stamp_ns > s)
        {
            open.before = Some((raw.index, raw.stamp_ns));
            pin = true;
        }
        let mut ready = Vec::new();
        for (i, w) in self.waiting.iter_mut().enumerate() {
            match w.after {
                Some((_, s)) if raw.stamp_ns > s => ready.push(i),
                _ if raw.stamp_ns >= w.target_ns && w.after.is_none_or(|(_, s)| raw.stamp_ns < s) => {
                    w.after = Some((raw.index, raw.stamp_ns));
                    pin = true;
                }
                _ => {}
            }
        }
        if pin {
            self.pin(raw);
        }
        for i in ready.into_iter().rev() {
            let w = self.waiting.remove(i);
            self.cut(w);
        }
        self.unpin_unused();
    }

    fn pin(&mut self, raw: &Raw) {
        if self.rec.pinned.contains_key(&raw.index) {
            return;
        }
        let tolerance = self.rec.ros.depth_tolerance_ns();
        let depth = self
            .depth_recent
            .iter()
            .map(|d| ((d.stamp_ns - raw.stamp_ns).abs(), d))
            .filter(|(diff, _)| *diff <= tolerance)
            .min_by_key(|(diff, _)| *diff)
            .map(|(diff, d)| (diff, d.cdr.clone()));
        self.rec.pinned.insert(raw.index, Pinned::new(raw.clone(), depth));
    }

    /// Drops the pinned frames that no open or waiting action refers to any more.
    fn unpin_unused(&mut self) {
        let mut used: HashSet<u64> = self.waiting.iter().map(|w| w.before).collect();
        used.extend(self.waiting.iter().filter_map(|w| w.after.map(|(i, _)| i)));
        used.extend(self.open.as_ref().and_then(|o| o.before.map(|(i, _)| i)));
        self.rec.pinned.retain(|i, _| used.contains(i));
    }

    fn on_depth(&mut self, offset: u64, cdr: Bytes) {
        let ros = self.rec.ros;
        let topic = &ros.depth_topic;
        let (stamp_ns, size) = match ImageMsg::decode(&cdr) {
            Ok(m) if DepthEncoding::from_ros(m.encoding).is_none() => {
                let e = ImageError::UnknownDepth(m.encoding.into());
                return self.damage(
                    offset,
                    DamageKind::BadMessage,
                    format!("depth image on {topic}: {e}; not used"),
                );
            }
            Ok(m) => (m.stamp_ns, ImageSize::new(m.width, m.height)),
            Err(e) => {
                let msg = format!("depth image on {topic} is not a sensor_msgs/msg/Image: {e}; not used");
                return self.damage(offset, DamageKind::BadMessage, msg);
            }
        };
        if let Some(c) = self.calibration()
            && c.image != size
        {
            let msg = format!(
                "depth image on {topic} stamped {stamp_ns} ns is {size}, the colour frames are {}: set [ingest.ros2] depth_topic to the depth aligned to the colour camera (a RealSense's /camera/aligned_depth_to_color/image_raw); the depth is not used, the frame is kept without it",
                c.image
            );
            return self.damage(offset, DamageKind::WrongImageSize, msg);
        }
        let tolerance = self.rec.ros.depth_tolerance_ns();
        for p in self.rec.pinned.values_mut() {
            let diff = (stamp_ns - p.raw.stamp_ns).abs();
            if diff <= tolerance && p.depth.as_ref().is_none_or(|(d, _)| diff < *d) {
                p.depth = Some((diff, cdr.clone()));
            }
        }
        self.depth_recent.push_back(RawDepth { stamp_ns, cdr });
        if self.depth_recent.len() > RECENT_DEPTH {
            self.depth_recent.pop_front();
        }
    }

    fn on_camera_info(&mut self, offset: u64, cdr: &[u8]) {
        if self.rec.camera_info.is_some() {
            return;
        }
        match CameraInfoMsg::decode(cdr) {
            Ok(info) => {
                self.rec.camera_info = Some(info);
                self.check_camera_info(offset);
            }
            Err(e) => {
                let msg = format!(
                    "camera info on {} is not a sensor_msgs/msg/CameraInfo: {e}; the intrinsics are taken from the next one",
                    self.rec.ros.camera_info_topic
                );
                self.damage(offset, DamageKind::BadMessage, msg);
            }
        }
    }

    fn check_camera_info(&mut self, offset: u64) {
        let (Some(info), Some(c)) = (&self.rec.camera_info, self.calibration()) else {
            return;
        };
        let (info_size, image) = (ImageSize::new(info.width, info.height), c.image);
        if std::mem::replace(&mut self.info_checked, true) {
            return;
        }
        if info_size != image {
            let msg = format!(
                "camera info on {} is for {info_size} images, the colour frames are {}: set [ingest.ros2] camera_info_topic to the colour camera's; its intrinsics are kept as recorded",
                self.rec.ros.camera_info_topic, image
            );
            self.damage(offset, DamageKind::WrongImageSize, msg);
        }
    }

    fn on_action(&mut self, offset: u64, log_time: u64, cdr: &[u8]) {
        let ros = self.rec.ros;
        let topic = &ros.action_topic;
        let parsed = if self.action_poses {
            msgs::PoseArrayMsg::decode(cdr)
                .map_err(|e| format!("is not a geometry_msgs/msg/PoseArray: {e}"))
                .and_then(|m| action::from_poses(&m))
        } else {
            msgs::decode_string(cdr)
                .map_err(|e| format!("is not a std_msgs/msg/String: {e}"))
                .and_then(|text| action::parse(text, &self.rec.ros.json))
        };
        let msg = match parsed {
            Ok(m) => m,
            Err(e) => {
                let msg = format!("action message on {topic} {e}; it is not used");
                return self.damage(offset, DamageKind::BadMessage, msg);
            }
        };
        let stamp = msg.stamp_ns.unwrap_or(log_time.min(i64::MAX as u64) as i64);
        match msg.phase {
            Phase::Start => self.on_start(offset, stamp, msg),
            Phase::Done => self.on_done(offset, stamp, msg),
            Phase::Reset => self.on_reset(offset),
        }
    }

    fn on_start(&mut self, offset: u64, start_ns: i64, msg: ActionMsg) {
        let id = msg.id.unwrap_or(self.next_action_id);
        self.next_action_id = id.saturating_add(1);
        if let Some(open) = self.open.take() {
            let m = format!(
                "action {} started at {} ns has no done message before action {id} started: it is not ingested (if your robot ends actions with another phase value, set [ingest.ros2.json] done)",
                open.id, open.start_ns
            );
            self.damage_at(open.part, open.offset, DamageKind::BadAction, m);
        }
        if let Some(last) = self.last_action_stamp
            && start_ns < last
        {
            let m = format!(
                "action {id} starts at {start_ns} ns, before the previous action was done at {last} ns: the action stamps go backwards (check the clock of the node publishing {}); it is not ingested",
                self.rec.ros.action_topic
            );
            return self.damage(offset, DamageKind::OutOfOrder, m);
        }
        let before = self
            .recent
            .iter()
            .filter(|r| r.stamp_ns < start_ns)
            .max_by_key(|r| r.stamp_ns)
            .cloned();
        self.open = Some(Open {
            id,
            start_ns,
            part: self.rec.part,
            offset,
            motion: msg.motion,
            source: msg.source,
            before: before.as_ref().map(|r| (r.index, r.stamp_ns)),
        });
        if let Some(raw) = before {
            self.pin(&raw);
        }
        self.unpin_unused();
    }

    fn on_done(&mut self, offset: u64, done_ns: i64, msg: ActionMsg) {
        let Some(open) = self.open.take_if(|o| msg.id.is_none_or(|id| id == o.id)) else {
            let id = msg.id.map_or_else(|| "without an id".to_string(), |id| id.to_string());
            let m = format!(
                "done message for action {id} on {}, which did not start (no start message before it): it is not ingested (set [ingest.ros2.json] start if your robot starts actions with another phase value)",
                self.rec.ros.action_topic
            );
            return self.damage(offset, DamageKind::BadAction, m);
        };
        self.last_action_stamp = Some(done_ns);
        let result = self.waiting_for(&open, offset, done_ns, msg.motion.or(open.motion));
        match result {
            Ok(w) => {
                self.waiting.push(w);
                // A frame received before the done message may already be stamped after the settle time.
                let recent: Vec<Raw> = self.recent.iter().cloned().collect();
                for raw in &recent {
                    self.offer_frame(raw);
                }
            }
            Err((part, at, kind, m)) => self.damage_at(part, at, kind, m),
        }
        self.unpin_unused();
    }

    fn waiting_for(
        &self,
        open: &Open,
        offset: u64,
        done_ns: i64,
        motion: Option<Motion>,
    ) -> Result<Waiting, (usize, u64, DamageKind, String)> {
        let here = self.rec.part;
        let id = open.id;
        if self.done_ids.contains(&id) {
            let m = format!(
                "action {id} repeats an action id already ingested from this recording; the repeat is not ingested"
            );
            return Err((here, offset, DamageKind::BadAction, m));
        }
        if done_ns < open.start_ns {
            let m = format!(
                "action {id} is done at {done_ns} ns, before it started at {} ns: its stamps go backwards; it is not ingested",
                open.start_ns
            );
            return Err((here, offset, DamageKind::OutOfOrder, m));
        }
        let motion = motion.ok_or_else(|| {
            let f = &self.rec.ros.json;
            let m = format!(
                "action {id} has no pick ({:?}) on its start or done message: set [ingest.ros2.json] pick and place (or theta and length) to your robot's field names; it is not ingested",
                f.pick
            );
            (open.part, open.offset, DamageKind::BadAction, m)
        })?;
        let calibration = self.calibration().ok_or_else(|| {
            let m = format!(
                "action {id} comes before any usable colour frame on {}: without the frame size the table calibration cannot be made; it is not ingested",
                self.rec.ros.rgb_topic
            );
            (open.part, open.offset, DamageKind::MissingFrame, m)
        })?;
        let action = motion.to_action(calibration).map_err(|e| {
            (
                open.part,
                open.offset,
                DamageKind::BadAction,
                format!("action {id}: {e}; it is not ingested"),
            )
        })?;
        let (before, _) = open.before.ok_or_else(|| {
            let m = format!(
                "action {id}: no colour frame on {} is stamped before it started at {} ns; it is not ingested",
                self.rec.ros.rgb_topic, open.start_ns
            );
            (open.part, open.offset, DamageKind::MissingFrame, m)
        })?;
        Ok(Waiting {
            id,
            start_ns: open.start_ns,
            done_ns,
            start_part: open.part,
            done_part: here,
            start_offset: open.offset,
            done_offset: offset,
            action,
            source: open.source.unwrap_or(Source::Random),
            before,
            target_ns: done_ns.saturating_add(self.rec.ros.settle_ns()),
            after: None,
        })
    }

    fn on_reset(&mut self, offset: u64) {
        if let Some(open) = self.open.take() {
            let m = format!(
                "action {} was still running (no done message) when the world was reset; it is not ingested",
                open.id
            );
            self.damage(offset, DamageKind::BadAction, m);
        }
        self.flush_waiting("the reset");
        self.close_episode("reset");
    }

    /// Cuts every waiting action that has an after frame; the others never get one.
    fn flush_waiting(&mut self, before_what: &str) {
        for w in std::mem::take(&mut self.waiting) {
            if w.after.is_some() {
                self.cut(w);
            } else {
                let m = format!(
                    "action {}: no colour frame on {} is stamped {} s or more after it was done at {} ns, before {before_what}: its after frame is missing ([ingest.ros2] settle_s sets the wait); it is not ingested",
                    w.id, self.rec.ros.rgb_topic, self.rec.ros.settle_s, w.done_ns
                );
                self.damage_at(w.done_part, w.done_offset, DamageKind::MissingFrame, m);
            }
        }
        self.unpin_unused();
    }

    fn close_episode(&mut self, by: &'static str) {
        let next = Episode::new(self.rec.episode.index + 1);
        let mut done = std::mem::replace(&mut self.rec.episode, next);
        done.ended_by = by;
        self.closed.push(done);
    }

    fn cut(&mut self, w: Waiting) {
        let Some((after, _)) = w.after else { return };
        let id = w.id;
        let cut = Cut {
            id,
            start_ns: w.start_ns,
            done_ns: w.done_ns,
            start_part: w.start_part,
            done_part: w.done_part,
            start_offset: w.start_offset,
            done_offset: w.done_offset,
            action: w.action,
            source: w.source,
            before: w.before,
            after,
        };
        if let Some(row) = self.rec.transition(&cut) {
            self.done_ids.insert(id);
            self.rec.rows.transitions.push(row);
            self.rec.report.counts.transitions += 1;
        }
    }

    /// Takes the rows staged so far if they are over the batch size.
    pub fn take_batch_if_full(&mut self) -> Option<Rows> {
        let limit = (self.rec.config.batch_mb.max(1) << 20) as usize;
        (self.rec.rows.frame_bytes >= limit).then(|| std::mem::take(&mut self.rec.rows))
    }

    /// Ends the recording: cuts what can be cut, reports what cannot, and returns the rows left.
    pub fn finish(mut self) -> (Rows, FileReport) {
        if let Some(note) = self.unrecognised() {
            self.rec.report.status = FileStatus::Unrecognised;
            self.rec.report.note = Some(note);
            return (Rows::default(), self.rec.report);
        }
        if let Some(open) = self.open.take() {
            let m = format!(
                "action {} started at {} ns has no done message before the end of the recording: it is not ingested (if your robot ends actions with another phase value, set [ingest.ros2.json] done)",
                open.id, open.start_ns
            );
            self.damage_at(open.part, open.offset, DamageKind::BadAction, m);
        }
        self.flush_waiting("the end of the recording");
        self.close_episode("end_of_log");
        for role in [Role::Depth, Role::CameraInfo] {
            let topic = role.topic(self.rec.ros).to_string();
            if !topic.is_empty() && !self.roles_seen.contains(role.key()) {
                let m = format!(
                    "[ingest.ros2] {} is {topic}, which the recording does not have ({}): set it to one of its topics, or to \"\"",
                    role.key(),
                    self.topic_list()
                );
                self.damage(0, DamageKind::MissingTopic, m);
            }
        }
        for ep in std::mem::take(&mut self.closed) {
            let row = self.rec.episode_row(&ep);
            self.rec.report.counts.frames_not_copied += ep.frames.saturating_sub(ep.copied);
            self.rec.rows.episodes.push(row);
        }
        self.rec.report.counts.episodes = self.rec.rows.episodes.len() as u64;
        (self.rec.rows, self.rec.report)
    }

    /// Why nothing can be taken from this recording with the configuration given, if so: it is
    /// then reported and not marked ingested, so a run with the right settings reads it.
    fn unrecognised(&self) -> Option<String> {
        // A damaged file is reported as damaged: what it lacks may be in the lost part.
        let structural = [
            DamageKind::NotMcap,
            DamageKind::Truncated,
            DamageKind::CorruptRecord,
            DamageKind::CorruptChunk,
        ];
        if structural.iter().any(|k| self.rec.report.damage_counts.contains_key(k)) {
            return None;
        }
        let unset = self.rec.ros.unset_keys();
        if !unset.is_empty() {
            return Some(format!(
                "a rosbag2 recording (topics: {}), but [ingest.ros2] does not map it: set {} (in ropeline.toml or with the --ros2-* flags of ropeline ingest; see docs/ros2.md) and run ingest again; nothing was taken and the file is not marked ingested",
                self.topic_list(),
                unset.join(", ")
            ));
        }
        let missing: Vec<String> = [Role::Rgb, Role::Action]
            .into_iter()
            .filter(|r| !self.roles_seen.contains(r.key()))
            .map(|r| format!("{} {}", r.key(), r.topic(self.rec.ros)))
            .collect();
        (!missing.is_empty() && self.rec.report.counts.transitions == 0).then(|| {
            format!(
                "the recording has no readable {} (its topics: {}): set [ingest.ros2] to its topics and run ingest again; nothing was taken and the file is not marked ingested",
                missing.join(" nor "),
                self.topic_list()
            )
        })
    }

    fn topic_list(&self) -> String {
        if self.topics.is_empty() {
            return "none".into();
        }
        self.topics
            .iter()
            .map(|(t, ty)| format!("{t} [{ty}]"))
            .collect::<Vec<_>>()
            .join(", ")
    }
}
