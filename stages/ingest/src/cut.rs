//! Cutting one file's message stream into episodes, transitions and the frames they use.
//!
//! Episodes are the stretches between resets (a reset result, or a failed action after which the
//! robot reset the world, closes one). A transition is one action result, matched to its request
//! by `action_id` and to its frames by the result's `frame_before` / `frame_after` ids (the MCAP
//! `sequence` of camera messages). Recent frames are kept in a bounded window until the result
//! that needs them arrives; frames no transition uses are counted, not copied.
//!
//! The round comes from the metadata record's `round` key (absent: 0, the random collection); each
//! transition's source from its action request. Frame ids are the camera sequence numbers; a robot
//! restart inside one file starts that sequence again, so a sequence number going backwards opens a
//! new camera generation: the window of older frames is flushed and later frame ids carry the
//! generation (`-g<n>-f<seq>`), so no two frames of a file share an id.

use std::collections::{BTreeMap, HashMap, HashSet, VecDeque};

use bytes::Bytes;

use ropeline_schemas::bus::{
    ActionRequest, ActionResult, CameraImageRef, JsonMessage, MCAP_METADATA_NAME, McapTopic, PixelEncoding, ResetResult,
};
use ropeline_schemas::rows::{EpisodeRow, FrameRow, TransitionRow};
use ropeline_schemas::{ActionGrid, CameraCalibration, ImageSize, Split};
use ropeline_vision::{RopeColour, SegmentConfig, TableColour};

use crate::config::IngestConfig;
use crate::frames::{self, Perceived};
use crate::reader::LogEvent;
use crate::report::{Damage, DamageKind, FileReport};

/// Rows ready to be staged.
#[derive(Debug, Default)]
pub struct Rows {
    pub episodes: Vec<EpisodeRow>,
    pub transitions: Vec<TransitionRow>,
    pub frames: Vec<FrameRow>,
    pub frame_bytes: usize,
}

/// What the file's metadata says.
struct FileMeta {
    robot: String,
    rope: Option<String>,
    table: Option<String>,
    seed: Option<u64>,
    calibration: CameraCalibration,
    calibration_json: String,
    segment: SegmentConfig,
    round: u32,
}

enum ChannelUse {
    Known(McapTopic),
    Ignored,
}

struct WindowFrame {
    /// Camera restarts seen in this file before the frame (0 until the first).
    generation: u32,
    seq: u32,
    episode: u32,
    offset: u64,
    stamp_ns: i64,
    size: ImageSize,
    /// RGB pixels, shared with the chunk they were read from: copied out only if a transition
    /// uses the frame (two of the ~30 frames an action logs).
    rgb: Bytes,
    depth: Option<Bytes>,
    perceived: Option<Perceived>,
    /// The episode of the first transition that uses it, once one does.
    copied_into: Option<u32>,
}

struct Episode {
    index: u32,
    started_at: Option<u64>,
    ended_at: u64,
    transitions: u32,
    flagged: u32,
    source: Option<String>,
    ended_by: &'static str,
}

impl Episode {
    fn new(index: u32) -> Self {
        Self {
            index,
            started_at: None,
            ended_at: 0,
            transitions: 0,
            flagged: 0,
            source: None,
            ended_by: "end_of_log",
        }
    }
}

/// The state of cutting one file.
pub struct Cutter<'c> {
    config: &'c IngestConfig,
    hash: String,
    short: String,
    file_name: String,
    meta: Option<FileMeta>,
    meta_missing_reported: bool,
    schemas: HashMap<u16, String>,
    channels: HashMap<u16, ChannelUse>,
    channel_names: HashMap<u16, String>,
    channel_schemas: HashMap<u16, u16>,
    topics: BTreeMap<McapTopic, u64>,
    last_log_time: u64,
    requests: HashMap<u64, (ActionRequest, u64)>,
    done_actions: HashSet<u64>,
    window: VecDeque<WindowFrame>,
    generation: u32,
    last_seq: Option<u32>,
    /// The sequence number of the file's first camera frame.
    first_seq: Option<u32>,
    /// Whether an action or reset result came before in this file.
    seen_a_result: bool,
    pending: Vec<(ActionResult, u64)>,
    episode: Episode,
    closed: Vec<Episode>,
    not_copied: BTreeMap<u32, u64>,
    seen_images: HashMap<[u8; 32], u32>,
    pub rows: Rows,
    pub report: FileReport,
}

impl<'c> Cutter<'c> {
    pub fn new(config: &'c IngestConfig, hash: String, file_name: String, report: FileReport) -> Self {
        let short = hash.chars().take(16).collect();
        Self {
            config,
            hash,
            short,
            file_name,
            meta: None,
            meta_missing_reported: false,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            channel_names: HashMap::new(),
            channel_schemas: HashMap::new(),
            topics: BTreeMap::new(),
            last_log_time: 0,
            requests: HashMap::new(),
            done_actions: HashSet::new(),
            window: VecDeque::new(),
            generation: 0,
            last_seq: None,
            first_seq: None,
            seen_a_result: false,
            pending: Vec::new(),
            episode: Episode::new(0),
            closed: Vec::new(),
            not_copied: BTreeMap::new(),
            seen_images: HashMap::new(),
            rows: Rows::default(),
            report,
        }
    }

    pub fn round(&self) -> u32 {
        self.meta.as_ref().map_or(0, |m| m.round)
    }

    fn damage(&mut self, offset: u64, kind: DamageKind, message: String) {
        self.report.add_damage(Damage::new(offset, kind, message));
    }

    pub fn on_event(&mut self, event: LogEvent) {
        match event {
            LogEvent::Metadata { offset, metadata } if metadata.name == MCAP_METADATA_NAME => {
                self.on_metadata(offset, &metadata.metadata)
            }
            LogEvent::Metadata { .. } => {}
            LogEvent::Schema { id, name, .. } => {
                self.schemas.insert(id, name);
            }
            LogEvent::Channel { offset, channel } => self.on_channel(offset, &channel),
            LogEvent::Message { offset, header, data } => self.on_message(offset, &header, &data),
            LogEvent::Damage(d) => self.report.add_damage(d),
            // Only a rosbag2 recording's read passes chunks over.
            LogEvent::Unread { .. } => {}
        }
    }

    fn on_metadata(&mut self, offset: u64, m: &BTreeMap<String, String>) {
        match parse_meta(m) {
            Ok(meta) => self.meta = Some(meta),
            Err(why) => self.damage(
                offset,
                DamageKind::BadMetadata,
                format!("ropeline metadata record: {why}"),
            ),
        }
    }

    fn on_channel(&mut self, offset: u64, c: &mcap::records::Channel) {
        // The summary repeats every channel the chunks declare; the second sight changes nothing
        // and must not report its damage twice.
        if self.channel_schemas.get(&c.id) == Some(&c.schema_id) && self.channel_names.get(&c.id) == Some(&c.topic) {
            return;
        }
        self.channel_schemas.insert(c.id, c.schema_id);
        let use_ = match McapTopic::from_name(&c.topic) {
            None => ChannelUse::Ignored,
            Some(topic) => {
                let expected = topic.schema().0;
                match self.schemas.get(&c.schema_id) {
                    Some(name) if name == expected => ChannelUse::Known(topic),
                    other => {
                        let got = other.map_or_else(
                            || format!("unknown schema id {}", c.schema_id),
                            |n| format!("schema {n:?}"),
                        );
                        let msg = format!(
                            "channel {} ({}) has {got}, expected {expected:?}: its messages are not read",
                            c.id, c.topic
                        );
                        self.damage(offset, DamageKind::UnknownSchema, msg);
                        ChannelUse::Ignored
                    }
                }
            }
        };
        if matches!(use_, ChannelUse::Ignored) && McapTopic::from_name(&c.topic).is_none() {
            self.report.foreign_topics.entry(c.topic.clone()).or_insert(0);
        }
        self.channels.insert(c.id, use_);
        self.channel_topics_insert(c);
    }

    fn channel_topics_insert(&mut self, c: &mcap::records::Channel) {
        if let Some(ChannelUse::Known(t)) = self.channels.get(&c.id) {
            self.topics.entry(*t).or_insert(0);
        }
        self.channel_names.insert(c.id, c.topic.clone());
    }

    fn on_message(&mut self, offset: u64, h: &mcap::records::MessageHeader, data: &Bytes) {
        self.report.counts.messages += 1;
        let topic = match self.channels.get(&h.channel_id) {
            Some(ChannelUse::Known(t)) => *t,
            Some(ChannelUse::Ignored) => {
                if let Some(name) = self.channel_names.get(&h.channel_id)
                    && let Some(n) = self.report.foreign_topics.get_mut(name)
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
        *self.topics.entry(topic).or_insert(0) += 1;
        if h.log_time < self.last_log_time {
            let msg = format!(
                "{} message log time {} is earlier than the previous message's {}; kept, matched by ids",
                topic.name(),
                h.log_time,
                self.last_log_time
            );
            self.damage(offset, DamageKind::OutOfOrder, msg);
        }
        self.last_log_time = self.last_log_time.max(h.log_time);
        if self.meta.is_none() {
            if !self.meta_missing_reported {
                self.meta_missing_reported = true;
                let msg = "no readable ropeline metadata record before the first message: without the calibration no transition can be cut".into();
                self.damage(offset, DamageKind::BadMetadata, msg);
            }
            return;
        }
        let ep = &mut self.episode;
        ep.started_at.get_or_insert(h.log_time);
        ep.ended_at = ep.ended_at.max(h.log_time);
        match topic {
            McapTopic::Rgb => self.on_rgb(offset, h, data),
            McapTopic::Depth => self.on_depth(offset, h, data),
            McapTopic::ActionRequest => self.on_request(offset, data),
            McapTopic::ActionResult => self.on_result(offset, data),
            McapTopic::ResetResult => self.on_reset(offset, data),
            _ => {}
        }
    }

    fn image_size(&self) -> ImageSize {
        self.meta.as_ref().map_or(ImageSize::new(0, 0), |m| m.calibration.image)
    }

    fn on_rgb(&mut self, offset: u64, h: &mcap::records::MessageHeader, data: &Bytes) {
        let image = match CameraImageRef::from_cdr(data) {
            Ok(i) if i.encoding == PixelEncoding::Rgb8 => i,
            Ok(i) => {
                let msg = format!(
                    "frame {} on /camera/rgb has encoding {}, expected rgb8; skipped",
                    h.sequence,
                    i.encoding.ros_name()
                );
                return self.damage(offset, DamageKind::BadMessage, msg);
            }
            Err(e) => {
                return self.damage(
                    offset,
                    DamageKind::BadMessage,
                    format!("frame {}: {e}; skipped", h.sequence),
                );
            }
        };
        let want = self.image_size();
        if image.size != want {
            let msg = format!(
                "frame {} is {}, but the calibrated camera image is {want}; skipped",
                h.sequence, image.size
            );
            return self.damage(offset, DamageKind::WrongImageSize, msg);
        }
        if self.last_seq.is_some_and(|last| h.sequence < last) {
            self.on_camera_restart();
        }
        self.last_seq = Some(h.sequence);
        self.first_seq.get_or_insert(h.sequence);
        let frame = WindowFrame {
            generation: self.generation,
            seq: h.sequence,
            episode: self.episode.index,
            offset,
            stamp_ns: image.stamp_ns,
            size: image.size,
            rgb: data.slice_ref(image.data),
            depth: None,
            perceived: None,
            copied_into: None,
        };
        self.window.push_back(frame);
        self.complete_pending();
        while self.window.len() > self.config.frame_window.max(2) {
            self.evict_oldest();
        }
    }

    fn on_depth(&mut self, offset: u64, h: &mcap::records::MessageHeader, data: &Bytes) {
        let want = self.image_size();
        match CameraImageRef::from_cdr(data) {
            Ok(d) if d.encoding == PixelEncoding::Depth32F && d.size == want => {
                if let Some(f) = self.window.iter_mut().rev().find(|f| f.seq == h.sequence) {
                    f.depth = Some(data.slice_ref(d.data));
                }
            }
            Ok(d) => {
                let msg = format!(
                    "depth of frame {} is {} {}, expected {want} 32FC1; ignored",
                    h.sequence,
                    d.size,
                    d.encoding.ros_name()
                );
                self.damage(offset, DamageKind::WrongImageSize, msg);
            }
            Err(e) => self.damage(
                offset,
                DamageKind::BadMessage,
                format!("depth of frame {}: {e}; ignored", h.sequence),
            ),
        }
    }

    fn on_request(&mut self, offset: u64, data: &[u8]) {
        let request = match ActionRequest::from_json(data) {
            Ok(r) => r,
            Err(e) => {
                return self.damage(
                    offset,
                    DamageKind::BadMessage,
                    format!("action request: {e}; its action is not ingested"),
                );
            }
        };
        if let Err(e) = request.validate(self.image_size()) {
            return self.damage(
                offset,
                DamageKind::BadAction,
                format!("{e}; the action is not ingested"),
            );
        }
        self.requests.insert(request.action_id, (request, offset));
    }

    fn on_result(&mut self, offset: u64, data: &[u8]) {
        let result = match ActionResult::from_json(data) {
            Ok(r) => r,
            Err(e) => return self.damage(offset, DamageKind::BadMessage, format!("action result: {e}; skipped")),
        };
        let first_in_file = !std::mem::replace(&mut self.seen_a_result, true);
        if !result.ok {
            self.report.counts.failed_actions += 1;
            self.requests.remove(&result.action_id);
            self.close_episode("reset");
            return;
        }
        if self.done_actions.contains(&result.action_id) {
            let msg = format!(
                "action result {} repeats one already ingested; the repeat is ignored",
                result.action_id
            );
            return self.damage(offset, DamageKind::BadMessage, msg);
        }
        if !self.requests.contains_key(&result.action_id) {
            let msg = format!(
                "action result {} has no valid request in the log (lost or invalid); skipped",
                result.action_id
            );
            return self.damage(offset, DamageKind::BadAction, msg);
        }
        if self.find(result.frame_before).is_none() {
            if first_in_file && self.precedes_this_file(result.frame_before) {
                return self.lost_at_rotation(&result);
            }
            let msg = format!(
                "action result {}: its before frame {} is not in the log (or not within the last {} frames); skipped",
                result.action_id, result.frame_before, self.config.frame_window
            );
            return self.damage(offset, DamageKind::MissingFrame, msg);
        }
        self.pending.push((result, offset));
        self.complete_pending();
    }

    /// Whether `frame_id` was taken before the file's first camera frame: the frame lies in an
    /// earlier file of the recording.
    fn precedes_this_file(&self, frame_id: u64) -> bool {
        let seq = frame_id as u32;
        self.generation == 0 && self.first_seq.is_none_or(|first| seq < first)
    }

    /// The file's first action starts from a frame of the previous file: a log written by a
    /// collector that did not repeat the shared frame when it rotated. Not damage (the file holds
    /// all it was given), but a transition the file cannot give by itself; counted and explained.
    fn lost_at_rotation(&mut self, result: &ActionResult) {
        self.requests.remove(&result.action_id);
        self.report.counts.lost_at_rotation += 1;
        let note = format!(
            "action result {}: its before frame {} lies in the previous file of this recording (the log was \
             rotated there by a collector that did not repeat the shared frame at the start of the new file); \
             this transition cannot be cut from this file alone and is not ingested",
            result.action_id, result.frame_before
        );
        tracing::warn!(file = %self.report.path, "{note}");
        self.report.note = Some(note);
    }

    fn on_reset(&mut self, offset: u64, data: &[u8]) {
        self.seen_a_result = true;
        if let Err(e) = ResetResult::from_json(data) {
            self.damage(
                offset,
                DamageKind::BadMessage,
                format!("reset result: {e}; treated as a reset"),
            );
        }
        self.close_episode("reset");
    }

    fn find(&self, frame_id: u64) -> Option<usize> {
        let seq = frame_id as u32;
        self.window.iter().rposition(|f| f.seq == seq)
    }

    fn close_episode(&mut self, by: &'static str) {
        self.drop_pending();
        let next = Episode::new(self.episode.index + 1);
        let mut done = std::mem::replace(&mut self.episode, next);
        done.ended_by = by;
        self.closed.push(done);
    }

    fn drop_pending(&mut self) {
        for (result, offset) in std::mem::take(&mut self.pending) {
            let msg = format!(
                "action result {}: its after frame {} never arrived; skipped",
                result.action_id, result.frame_after
            );
            self.damage(offset, DamageKind::MissingFrame, msg);
        }
    }

    fn complete_pending(&mut self) {
        let pending = std::mem::take(&mut self.pending);
        for (result, offset) in pending {
            match (self.find(result.frame_before), self.find(result.frame_after)) {
                (Some(b), Some(a)) => self.transition(&result, offset, b, a),
                _ => self.pending.push((result, offset)),
            }
        }
    }

    /// Segments window frame `i` once; a frame that cannot be segmented is reported (with the
    /// action that needed it) and its transition is not cut.
    fn perceive_at(&mut self, i: usize, action_id: u64) -> bool {
        let Some(meta) = &self.meta else { return false };
        let (mut seg, n) = (meta.segment, self.config.point_count);
        if self.config.depth_min_height_m > 0.0 {
            seg.min_height_above_table_m = Some(self.config.depth_min_height_m);
        }
        let f = &mut self.window[i];
        if f.perceived.is_none() {
            match frames::perceive(&f.rgb, f.depth.as_deref(), f.size, &seg, n) {
                Ok(p) => f.perceived = Some(p),
                Err(e) => {
                    let (offset, seq) = (f.offset, f.seq);
                    let msg = format!(
                        "frame {seq} of action {action_id} cannot be segmented: {e}; the action is not ingested"
                    );
                    self.damage(offset, DamageKind::BadMessage, msg);
                    return false;
                }
            }
        }
        true
    }

    fn transition(&mut self, result: &ActionResult, result_offset: u64, b: usize, a: usize) {
        let Some((request, request_offset)) = self.requests.remove(&result.action_id) else {
            return;
        };
        if !(self.perceive_at(b, result.action_id) && self.perceive_at(a, result.action_id)) {
            return;
        }
        let Some(row) = self.transition_row(&request, request_offset, result, result_offset, b, a) else {
            return;
        };
        let flagged =
            row.pick_missed_rope || row.barely_moved || row.rope_left_workspace || row.frozen_frame || row.slipped;
        for i in [b, a] {
            let f = &mut self.window[i];
            f.copied_into.get_or_insert(self.episode.index);
        }
        let ep = &mut self.episode;
        ep.transitions += 1;
        ep.flagged += u32::from(flagged);
        ep.source.get_or_insert_with(|| row.source.clone());
        self.report.counts.transitions += 1;
        self.report.counts.flagged_transitions += u64::from(flagged);
        self.report.counts.slipped_transitions += u64::from(row.slipped);
        self.done_actions.insert(result.action_id);
        self.rows.transitions.push(row);
    }

    fn episode_id(&self, index: u32) -> String {
        format!("{}-e{index:05}", self.short)
    }

    fn frame_id(&self, generation: u32, seq: u32) -> String {
        match generation {
            0 => format!("{}-f{seq}", self.short),
            g => format!("{}-g{g}-f{seq}", self.short),
        }
    }

    /// The camera's sequence went backwards: results from now on name the new frames, so the
    /// older ones leave the window (copied if a transition used them, counted otherwise).
    fn on_camera_restart(&mut self) {
        while !self.window.is_empty() {
            self.evict_oldest();
        }
        self.generation += 1;
    }

    fn transition_row(
        &mut self,
        request: &ActionRequest,
        request_offset: u64,
        result: &ActionResult,
        result_offset: u64,
        b: usize,
        a: usize,
    ) -> Option<TransitionRow> {
        let meta = self.meta.as_ref()?;
        let action = request.validate(meta.calibration.image).ok()?;
        let labels = ActionGrid::new(meta.calibration.image).encode(&action).ok()?;
        let pick_m = meta.calibration.to_table(action.pick());
        let drop_px = meta
            .calibration
            .to_pixel(pick_m.displaced(action.theta(), action.length_m()));
        let (before, after) = (&self.window[b], &self.window[a]);
        let (pb, pa) = (before.perceived.as_ref()?, after.perceived.as_ref()?);
        let displacement = frames::displacement_px(&pb.mask, &pa.mask);
        let repeats_earlier =
            |f: &WindowFrame, p: &Perceived| self.seen_images.get(&p.image_hash).is_some_and(|&s| s != f.seq);
        let frozen = pb.image_hash == pa.image_hash || repeats_earlier(after, pa);
        let pick_missed = !result.grasped
            || !frames::rope_near(&pb.mask, action.pick().x, action.pick().y, self.config.pick_radius_px);
        let episode_id = self.episode_id(self.episode.index);
        let step = self.episode.transitions;
        let row = TransitionRow {
            transition_id: format!("{episode_id}-t{step:05}"),
            split: Split::for_episode(&episode_id, self.config.val_per_mille)
                .as_str()
                .into(),
            episode_id,
            round: meta.round,
            step,
            action_id: request.action_id,
            source: request.source.as_str().into(),
            before_frame_id: self.frame_id(before.generation, before.seq),
            after_frame_id: self.frame_id(after.generation, after.seq),
            image_width: meta.calibration.image.width,
            image_height: meta.calibration.image.height,
            pick_px_x: action.pick().x as f32,
            pick_px_y: action.pick().y as f32,
            drop_px_x: drop_px.x as f32,
            drop_px_y: drop_px.y as f32,
            pick_m_x: pick_m.x,
            pick_m_y: pick_m.y,
            theta_rad: action.theta(),
            length_m: action.length_m(),
            pick_class: labels.pick.index() as u16,
            theta_bin: labels.theta.index() as u8,
            length_bin: labels.length.index() as u8,
            started_at_ns: result.started_at_ns,
            settled_at_ns: result.settled_at_ns,
            source_file_hash: self.hash.clone(),
            request_log_offset: request_offset,
            result_log_offset: result_offset,
            rope_displacement_px: displacement,
            pick_missed_rope: pick_missed,
            barely_moved: displacement < self.config.barely_moved_px,
            rope_left_workspace: frames::left_workspace(&pa.mask),
            frozen_frame: frozen,
            slipped: result.slipped,
        };
        let (bh, bs, ah, as_) = (pb.image_hash, before.seq, pa.image_hash, after.seq);
        self.seen_images.entry(bh).or_insert(bs);
        self.seen_images.entry(ah).or_insert(as_);
        Some(row)
    }

    fn evict_oldest(&mut self) {
        let Some(f) = self.window.pop_front() else { return };
        match f.copied_into {
            Some(episode) => self.copy_frame(f, episode),
            None => *self.not_copied.entry(f.episode).or_insert(0) += 1,
        }
    }

    fn copy_frame(&mut self, f: WindowFrame, episode: u32) {
        let Some(p) = f.perceived else { return };
        let Some(meta) = &self.meta else { return };
        let row = FrameRow {
            frame_id: self.frame_id(f.generation, f.seq),
            episode_id: self.episode_id(episode),
            round: meta.round,
            captured_at_ns: f.stamp_ns,
            width: f.size.width,
            height: f.size.height,
            encoding: "rgb8".into(),
            depth_encoding: f.depth.as_ref().map(|_| "32FC1".into()),
            depth: f.depth.map(|d| d.to_vec()),
            rope_pixel_count: p.mask.count() as u32,
            mask: frames::mask_bits(&p.mask),
            points_px: p.points,
            thumbnail: p.thumbnail,
            source_file_hash: self.hash.clone(),
            log_offset: f.offset,
            image: f.rgb.to_vec(),
        };
        self.rows.frame_bytes += row.image.len() + row.depth.as_ref().map_or(0, Vec::len) + row.mask.len();
        self.report.counts.frames_copied += 1;
        self.rows.frames.push(row);
    }

    /// Takes the rows staged so far if they are over the batch size.
    pub fn take_batch_if_full(&mut self) -> Option<Rows> {
        let limit = (self.config.batch_mb.max(1) << 20) as usize;
        (self.rows.frame_bytes >= limit).then(|| std::mem::take(&mut self.rows))
    }

    /// Ends the file: flushes the window, closes the last episode, checks the topics, and returns
    /// the remaining rows (episode rows included).
    pub fn finish(mut self) -> (Rows, FileReport) {
        self.drop_pending();
        while !self.window.is_empty() {
            self.evict_oldest();
        }
        let last = std::mem::replace(&mut self.episode, Episode::new(0));
        self.closed.push(last);
        self.check_topics();
        let closed = std::mem::take(&mut self.closed);
        if self.meta.is_some() {
            for ep in closed {
                let row = self.episode_row(ep);
                self.rows.episodes.push(row);
            }
        }
        self.report.counts.episodes = self.rows.episodes.len() as u64;
        self.report.counts.frames_not_copied = self.not_copied.values().sum();
        self.mark_if_unrecognised();
        (self.rows, self.report)
    }

    /// A file read cleanly that has neither ropeline's metadata record nor any of its topics is no
    /// ropeline log: it is reported as such, and not marked ingested, so that a later run with the
    /// settings that read it (a rosbag2 mapping, say) takes it.
    fn mark_if_unrecognised(&mut self) {
        if self.meta.is_some() || !self.topics.is_empty() || self.report.damage_total() > 0 {
            return;
        }
        let topics: Vec<&str> = self.channel_names.values().map(String::as_str).collect();
        let topics = if topics.is_empty() {
            "none".to_string()
        } else {
            let mut t = topics;
            t.sort_unstable();
            t.join(", ")
        };
        self.report.status = crate::report::FileStatus::Unrecognised;
        self.report.note = Some(format!(
            "not a log ingest can read: no ropeline metadata record and none of ropeline's topics (its topics: {topics}); ingest reads ropeline logs and rosbag2 recordings (MCAP profile \"ros2\", mapped by [ingest.ros2], see docs/ros2.md). Nothing was taken and the file is not marked ingested, so a later run reads it again"
        ));
    }

    fn check_topics(&mut self) {
        if self.meta.is_none() {
            return;
        }
        for topic in [McapTopic::Rgb, McapTopic::ActionRequest, McapTopic::ActionResult] {
            if !self.topics.contains_key(&topic) {
                let msg = format!(
                    "no {} messages in the file: no transitions can be cut without them",
                    topic.name()
                );
                self.damage(0, DamageKind::MissingTopic, msg);
            }
        }
    }

    fn episode_row(&self, ep: Episode) -> EpisodeRow {
        let id = self.episode_id(ep.index);
        let meta = self.meta.as_ref();
        EpisodeRow {
            split: Split::for_episode(&id, self.config.val_per_mille).as_str().into(),
            episode_id: id,
            round: self.round(),
            source: ep.source.unwrap_or_else(|| "random".into()),
            source_file_hash: self.hash.clone(),
            source_file_name: self.file_name.clone(),
            episode_index: ep.index,
            started_at_ns: ep.started_at.unwrap_or(ep.ended_at) as i64,
            ended_at_ns: ep.ended_at as i64,
            transition_count: ep.transitions,
            frames_not_copied: self.not_copied.get(&ep.index).copied().unwrap_or(0),
            ended_by: ep.ended_by.into(),
            robot: meta.map_or_else(String::new, |m| m.robot.clone()),
            rope_preset: meta.and_then(|m| m.rope.clone()),
            table_preset: meta.and_then(|m| m.table.clone()),
            seed: meta.and_then(|m| m.seed),
            calibration_json: meta.map_or_else(String::new, |m| m.calibration_json.clone()),
            flagged_transitions: ep.flagged,
        }
    }
}

fn parse_meta(m: &BTreeMap<String, String>) -> Result<FileMeta, String> {
    let calibration_json = m.get("calibration").ok_or("no calibration key")?.clone();
    let calibration: CameraCalibration =
        serde_json::from_str(&calibration_json).map_err(|e| format!("calibration is not valid JSON: {e}"))?;
    let rope = m.get("rope").cloned();
    let table = m.get("table").cloned();
    let rope_c: RopeColour = rope.as_deref().unwrap_or("red").parse().map_err(|e| format!("{e}"))?;
    let table_c: TableColour = table
        .as_deref()
        .unwrap_or("green")
        .parse()
        .map_err(|e| format!("{e}"))?;
    let round = match m.get("round") {
        Some(r) => r.parse().map_err(|_| format!("round {r:?} is not a number"))?,
        None => 0,
    };
    Ok(FileMeta {
        robot: m.get("robot").cloned().unwrap_or_default(),
        seed: m.get("collector_seed").and_then(|s| s.parse().ok()),
        rope,
        table,
        calibration,
        calibration_json,
        segment: SegmentConfig::for_presets(rope_c, table_c),
        round,
    })
}
