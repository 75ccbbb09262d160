//! The store rows of a rosbag2 recording: a transition from an action and its two frames, the
//! frames it uses (decoded into the store's `rgb8` and `32FC1` layouts and segmented), and the
//! episodes.

use std::collections::{BTreeMap, HashMap, HashSet};

use bytes::Bytes;
use ropeline_schemas::rows::{EpisodeRow, FrameRow, TransitionRow};
use ropeline_schemas::{Action, ActionGrid, CameraCalibration, ImageSize, Source, Split};
use ropeline_vision::SegmentConfig;

use super::config::Ros2Config;
use super::image;
use super::msgs::{CameraInfoMsg, CompressedImageMsg, ImageMsg};
use crate::config::IngestConfig;
use crate::cut::Rows;
use crate::frames::{self, Perceived};
use crate::report::{Damage, DamageKind, FileReport, SplitRequest};

/// A colour frame as read: the whole CDR message, decoded again only if a transition uses it.
#[derive(Debug, Clone)]
pub(super) struct Raw {
    pub index: u64,
    /// The split file it is in, and its offset there.
    pub part: usize,
    pub offset: u64,
    pub stamp_ns: i64,
    pub episode: u32,
    /// A `sensor_msgs/msg/CompressedImage` rather than an `Image`.
    pub compressed: bool,
    pub cdr: Bytes,
}

/// An episode being cut.
pub(super) struct Episode {
    pub index: u32,
    pub started_at: Option<u64>,
    pub ended_at: u64,
    pub transitions: u32,
    pub flagged: u32,
    pub source: Option<String>,
    pub ended_by: &'static str,
    /// Colour frames read in it, and how many of them went into the frames table.
    pub frames: u64,
    pub copied: u64,
}

impl Episode {
    pub fn new(index: u32) -> Self {
        Self {
            index,
            started_at: None,
            ended_at: 0,
            transitions: 0,
            flagged: 0,
            source: None,
            ended_by: "end_of_log",
            frames: 0,
            copied: 0,
        }
    }

    /// Its messages include some logged from `first` to `last`.
    pub fn spans(&mut self, first: u64, last: u64) {
        self.started_at = Some(self.started_at.map_or(first, |s| s.min(first)));
        self.ended_at = self.ended_at.max(last);
    }
}

/// A done action with both its frames found.
pub(super) struct Cut {
    pub id: u64,
    pub start_ns: i64,
    pub done_ns: i64,
    pub start_part: usize,
    pub done_part: usize,
    pub start_offset: u64,
    pub done_offset: u64,
    pub action: Action,
    pub source: Source,
    pub before: u64,
    pub after: u64,
}

/// One file of a recording: a bag folder's split file, or the one file of a recording that is not split.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Part {
    pub name: String,
    /// BLAKE3 of the file, 64 hex digits.
    pub hash: String,
}

/// What the rows of one recording are made from, and the rows and report made so far.
pub(super) struct Recording<'c> {
    pub config: &'c IngestConfig,
    pub ros: &'c Ros2Config,
    /// The recording's identity: its file's hash, or a bag folder's (see `run`); episode and frame
    /// ids start with it, while each row's `source_file_hash` is that of the file its messages are in.
    pub hash: String,
    pub short: String,
    /// The file's name, or the bag folder's.
    pub file_name: String,
    pub parts: Vec<Part>,
    /// The split file being read.
    pub part: usize,
    /// Problems name the split file they are in.
    named_parts: bool,
    /// Made from `[ingest.ros2] table_to_image` and the first colour frame's size.
    pub calibration: Option<Result<CameraCalibration, String>>,
    pub camera_info: Option<CameraInfoMsg>,
    /// Frames an open or waiting action holds, by index.
    pub pinned: BTreeMap<u64, Pinned>,
    pub episode: Episode,
    emitted: HashSet<u64>,
    seen_images: HashMap<[u8; 32], u64>,
    pub rows: Rows,
    pub report: FileReport,
}

/// A colour frame an action holds, with the depth image matched to it (stamp difference, CDR).
pub(super) struct Pinned {
    pub raw: Raw,
    pub depth: Option<(i64, Bytes)>,
    decoded: Option<Decoded>,
}

struct Decoded {
    size: ImageSize,
    rgb: Vec<u8>,
    depth: Option<Vec<u8>>,
    perceived: Perceived,
}

impl Pinned {
    pub fn new(raw: Raw, depth: Option<(i64, Bytes)>) -> Self {
        Self {
            raw,
            depth,
            decoded: None,
        }
    }
}

impl<'c> Recording<'c> {
    pub fn new(
        config: &'c IngestConfig,
        hash: String,
        file_name: String,
        report: FileReport,
        parts: Vec<Part>,
        named_parts: bool,
    ) -> Self {
        Self {
            config,
            ros: &config.ros2,
            short: hash.chars().take(16).collect(),
            hash,
            file_name,
            parts,
            part: 0,
            named_parts,
            calibration: None,
            camera_info: None,
            pinned: BTreeMap::new(),
            episode: Episode::new(0),
            emitted: HashSet::new(),
            seen_images: HashMap::new(),
            rows: Rows::default(),
            report,
        }
    }

    /// A problem at `offset` of the split file being read.
    pub fn damage(&mut self, offset: u64, kind: DamageKind, message: String) {
        self.damage_at(self.part, offset, kind, message);
    }

    /// A problem at `offset` of split file `part`.
    pub fn damage_at(&mut self, part: usize, offset: u64, kind: DamageKind, message: String) {
        self.add_damage_in(part, Damage::new(offset, kind, message));
    }

    /// A problem the reader found in the split file being read.
    pub fn add_damage(&mut self, d: Damage) {
        self.add_damage_in(self.part, d);
    }

    fn add_damage_in(&mut self, part: usize, mut d: Damage) {
        if self.named_parts {
            d.file = self.parts.get(part).map(|p| p.name.clone());
        }
        self.report.add_damage(d);
    }

    /// The hash of split file `part`.
    pub fn part_hash(&self, part: usize) -> String {
        self.parts
            .get(part)
            .map_or_else(|| self.hash.clone(), |p| p.hash.clone())
    }

    pub fn calibration(&self) -> Option<&CameraCalibration> {
        self.calibration.as_ref().and_then(|c| c.as_ref().ok())
    }

    pub fn transition(&mut self, cut: &Cut) -> Option<TransitionRow> {
        transition(self, cut)
    }

    pub fn episode_row(&self, ep: &Episode) -> EpisodeRow {
        episode(self, ep)
    }
}

/// Decodes and segments pinned frame `index` once; a frame that cannot be is reported with the
/// action that needed it.
fn decode(c: &mut Recording<'_>, index: u64, action: u64) -> bool {
    let segment = segment_config(c);
    let point_count = c.config.point_count;
    let depth_topic = c.ros.depth_topic.clone();
    let calibrated = c.calibration().map(|cal| cal.image);
    let Some(p) = c.pinned.get_mut(&index) else {
        return false;
    };
    if p.decoded.is_some() {
        return true;
    }
    let (part, offset) = (p.raw.part, p.raw.offset);
    let colour = if p.raw.compressed {
        CompressedImageMsg::decode(&p.raw.cdr)
            .map_err(|e| e.to_string())
            .and_then(|m| image::compressed_to_rgb8(&m).map_err(|e| e.to_string()))
    } else {
        ImageMsg::decode(&p.raw.cdr)
            .map_err(|e| e.to_string())
            .and_then(|m| image::to_rgb8(&m).map_err(|e| e.to_string()))
    };
    let want = calibrated;
    let (size, rgb) = match colour {
        Ok((size, _)) if Some(size) != want => {
            let m = format!(
                "frame {index} of action {action} decodes to {size}, the recording's colour frames are {}: the action is not ingested",
                want.map_or_else(|| "unknown".to_string(), |s| s.to_string())
            );
            c.damage_at(part, offset, DamageKind::WrongImageSize, m);
            return false;
        }
        Ok(v) => v,
        Err(e) => {
            let m = format!("frame {index} of action {action} does not decode: {e}; the action is not ingested");
            c.damage_at(part, offset, DamageKind::BadMessage, m);
            return false;
        }
    };
    let mut problem = None;
    let depth = p.depth.as_ref().and_then(|(_, cdr)| {
        let decoded = ImageMsg::decode(cdr)
            .map_err(|e| e.to_string())
            .and_then(|m| image::to_depth_m(&m).map_err(|e| e.to_string()));
        match decoded {
            Ok((s, d)) if s == size => Some(d),
            Ok((s, _)) => {
                problem = Some(format!("is {s}, the colour frame {size}"));
                None
            }
            Err(e) => {
                problem = Some(e);
                None
            }
        }
    });
    let perceived = frames::perceive(&rgb, depth.as_deref(), size, &segment, point_count);
    p.decoded = perceived.as_ref().ok().map(|perceived| Decoded {
        size,
        rgb,
        depth,
        perceived: perceived.clone(),
    });
    if let Some(e) = problem {
        let m = format!("the depth image on {depth_topic} of frame {index} {e}; the frame is kept without depth");
        c.damage_at(part, offset, DamageKind::BadMessage, m);
    }
    match perceived {
        Ok(_) => true,
        Err(e) => {
            let m = format!("frame {index} of action {action} cannot be segmented: {e}; the action is not ingested");
            c.damage_at(part, offset, DamageKind::BadMessage, m);
            false
        }
    }
}

fn segment_config(c: &Recording<'_>) -> SegmentConfig {
    let mut seg = SegmentConfig::for_presets(c.ros.rope, c.ros.table);
    if c.config.depth_min_height_m > 0.0 {
        seg.min_height_above_table_m = Some(c.config.depth_min_height_m);
    }
    seg
}

fn episode_id(c: &Recording<'_>, index: u32) -> String {
    format!("{}-e{index:05}", c.short)
}

fn frame_id(c: &Recording<'_>, index: u64) -> String {
    format!("{}-f{index}", c.short)
}

/// The transition of a done action whose before and after frames are pinned, with its frames
/// staged; `None` (reported) when a frame does not decode.
fn transition(c: &mut Recording<'_>, w: &Cut) -> Option<TransitionRow> {
    let after = w.after;
    if !(decode(c, w.before, w.id) && decode(c, after, w.id)) {
        return None;
    }
    let calibration = c.calibration()?.clone();
    let labels = ActionGrid::new(calibration.image).encode(&w.action).ok()?;
    let pick_m = calibration.to_table(w.action.pick());
    let drop_px = calibration.to_pixel(pick_m.displaced(w.action.theta(), w.action.length_m()));
    let (b, a) = (c.pinned.get(&w.before)?, c.pinned.get(&after)?);
    let (pb, pa) = (&b.decoded.as_ref()?.perceived, &a.decoded.as_ref()?.perceived);
    let displacement = frames::displacement_px(&pb.mask, &pa.mask);
    let repeats = |index: u64, p: &Perceived| c.seen_images.get(&p.image_hash).is_some_and(|&s| s != index);
    let frozen = pb.image_hash == pa.image_hash || repeats(after, pa);
    let pick = w.action.pick();
    let pick_missed = !frames::rope_near(&pb.mask, pick.x, pick.y, c.config.pick_radius_px);
    let left = frames::left_workspace(&pa.mask);
    let (bh, ah) = (pb.image_hash, pa.image_hash);
    let episode_id = episode_id(c, c.episode.index);
    let step = c.episode.transitions;
    let row = TransitionRow {
        transition_id: format!("{episode_id}-t{step:05}"),
        split: Split::for_episode(&episode_id, c.config.val_per_mille).as_str().into(),
        episode_id,
        round: c.ros.round,
        step,
        action_id: w.id,
        source: w.source.as_str().into(),
        before_frame_id: frame_id(c, w.before),
        after_frame_id: frame_id(c, after),
        image_width: calibration.image.width,
        image_height: calibration.image.height,
        pick_px_x: pick.x as f32,
        pick_px_y: pick.y as f32,
        drop_px_x: drop_px.x as f32,
        drop_px_y: drop_px.y as f32,
        pick_m_x: pick_m.x,
        pick_m_y: pick_m.y,
        theta_rad: w.action.theta(),
        length_m: w.action.length_m(),
        pick_class: labels.pick.index() as u16,
        theta_bin: labels.theta.index() as u8,
        length_bin: labels.length.index() as u8,
        started_at_ns: w.start_ns,
        settled_at_ns: w.done_ns,
        source_file_hash: c.part_hash(w.done_part),
        request_log_offset: w.start_offset,
        result_log_offset: w.done_offset,
        rope_displacement_px: displacement,
        pick_missed_rope: pick_missed,
        barely_moved: displacement < c.config.barely_moved_px,
        rope_left_workspace: left,
        frozen_frame: frozen,
        slipped: false,
    };
    if w.start_part != w.done_part {
        let file = c.parts.get(w.start_part);
        c.report.split_requests.push(SplitRequest {
            transition_id: row.transition_id.clone(),
            file: file.map(|p| p.name.clone()).unwrap_or_default(),
            file_hash: c.part_hash(w.start_part),
            offset: w.start_offset,
        });
    }
    c.seen_images.entry(bh).or_insert(w.before);
    c.seen_images.entry(ah).or_insert(after);
    let flagged = row.pick_missed_rope || row.barely_moved || row.rope_left_workspace || row.frozen_frame;
    let ep = &mut c.episode;
    ep.transitions += 1;
    ep.flagged += u32::from(flagged);
    ep.source.get_or_insert_with(|| row.source.clone());
    c.report.counts.flagged_transitions += u64::from(flagged);
    stage_frame(c, w.before);
    stage_frame(c, after);
    Some(row)
}

/// Stages a pinned frame's row once, in the episode of the first transition that uses it.
fn stage_frame(c: &mut Recording<'_>, index: u64) {
    if !c.emitted.insert(index) {
        return;
    }
    let episode_id = episode_id(c, c.episode.index);
    let id = frame_id(c, index);
    let Some(p) = c.pinned.get(&index) else { return };
    let Some(d) = &p.decoded else { return };
    let row = FrameRow {
        frame_id: id,
        episode_id,
        round: c.ros.round,
        captured_at_ns: p.raw.stamp_ns,
        width: d.size.width,
        height: d.size.height,
        encoding: "rgb8".into(),
        depth_encoding: d.depth.as_ref().map(|_| "32FC1".into()),
        depth: d.depth.clone(),
        rope_pixel_count: d.perceived.mask.count() as u32,
        mask: frames::mask_bits(&d.perceived.mask),
        points_px: d.perceived.points.clone(),
        thumbnail: d.perceived.thumbnail.clone(),
        source_file_hash: c.part_hash(p.raw.part),
        log_offset: p.raw.offset,
        image: d.rgb.clone(),
    };
    let frame_episode = p.raw.episode;
    c.rows.frame_bytes += row.image.len() + row.depth.as_ref().map_or(0, Vec::len) + row.mask.len();
    c.report.counts.frames_copied += 1;
    c.rows.frames.push(row);
    if frame_episode == c.episode.index {
        c.episode.copied += 1;
    }
}

/// The row of a finished episode. The calibration recorded with it is the one from
/// `[ingest.ros2] table_to_image`, with the camera's intrinsics where the recording has them.
fn episode(c: &Recording<'_>, ep: &Episode) -> EpisodeRow {
    let id = episode_id(c, ep.index);
    let mut calibration = c
        .calibration()
        .and_then(|cal| serde_json::to_value(cal).ok())
        .unwrap_or(serde_json::Value::Null);
    if let (Some(obj), Some(info)) = (calibration.as_object_mut(), &c.camera_info) {
        obj.insert("camera_info".into(), serde_json::to_value(info).unwrap_or_default());
    }
    EpisodeRow {
        split: Split::for_episode(&id, c.config.val_per_mille).as_str().into(),
        episode_id: id,
        round: c.ros.round,
        source: ep.source.clone().unwrap_or_else(|| "random".into()),
        source_file_hash: c.hash.clone(),
        source_file_name: c.file_name.clone(),
        episode_index: ep.index,
        started_at_ns: ep.started_at.unwrap_or(ep.ended_at) as i64,
        ended_at_ns: ep.ended_at as i64,
        transition_count: ep.transitions,
        frames_not_copied: ep.frames.saturating_sub(ep.copied),
        ended_by: ep.ended_by.into(),
        robot: c.ros.robot.clone(),
        rope_preset: Some(serde_plain(&c.ros.rope)),
        table_preset: Some(serde_plain(&c.ros.table)),
        seed: None,
        calibration_json: calibration.to_string(),
        flagged_transitions: ep.flagged,
    }
}

/// A unit enum's serde name (`white_jute`).
fn serde_plain<T: serde::Serialize>(v: &T) -> String {
    serde_json::to_value(v)
        .ok()
        .and_then(|v| v.as_str().map(str::to_string))
        .unwrap_or_default()
}
