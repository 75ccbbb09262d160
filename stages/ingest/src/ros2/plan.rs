//! Which chunks of a recording hold a frame ingest keeps. A 30 Hz camera logs ~30 frames a second
//! and a transition keeps two, so most chunks need not be decompressed: the chunks holding the
//! action messages are read first (the chunk index names each chunk's channels), and then only the
//! chunks logged within `frame_latency_s` of an action's start or of its settle time (the chunk
//! index gives each chunk's log-time range), since a frame is logged when it arrives, a little
//! after its stamp. A file without a usable summary, or whose actions cannot be found this way, is
//! read whole. The split files of a bag are planned together, by the actions of all of them.

use std::collections::BTreeSet;
use std::path::Path;

use super::action::{self, Phase};
use super::config::Ros2Config;
use super::msgs;
use crate::reader::{ChunkSelection, LogEvent, ReadLimits, read_log_selected, summary_index};

/// The chunks to decompress for `ros`'s mapping of the recording at `path`.
pub fn chunks_to_read(path: &Path, limits: ReadLimits, ros: &Ros2Config) -> ChunkSelection {
    chunks_to_read_all(&[path], limits, ros)
        .pop()
        .unwrap_or(ChunkSelection::All)
}

/// The chunks to decompress of each file of one recording read as a stream (a bag's split
/// files): an action's before or after frame may lie in the file before or after the one holding
/// the action, so every file's chunks are chosen by the actions of all of them. If the actions of
/// any file cannot be found, every file is read whole.
pub fn chunks_to_read_all(paths: &[&Path], limits: ReadLimits, ros: &Ros2Config) -> Vec<ChunkSelection> {
    let whole = || vec![ChunkSelection::All; paths.len()];
    if ros.read_every_chunk || !ros.unset_keys().is_empty() {
        return whole();
    }
    let mut files = Vec::with_capacity(paths.len());
    let mut times = Vec::new();
    for path in paths {
        let Some(file) = FilePlan::load(path, limits, ros, &mut times) else {
            return whole();
        };
        files.push(file);
    }
    let latency = ros.frame_latency_ns();
    let settle = ros.settle_ns();
    let windows: Vec<(i64, i64)> = times
        .iter()
        .map(|&(phase, t)| match phase {
            Phase::Start => (t - latency, t + latency),
            Phase::Done | Phase::Reset => (t + settle - latency, t + settle + latency),
        })
        .collect();
    files.into_iter().map(|f| f.select(&windows)).collect()
}

/// One file's chunk index, and the chunks it must read whatever the windows.
struct FilePlan {
    index: crate::reader::SummaryIndex,
    read: BTreeSet<u64>,
}

impl FilePlan {
    /// The file's index and its action and first camera-info chunks; its actions' phases and
    /// stamps are added to `times`. `None` when its actions cannot be found this way.
    fn load(path: &Path, limits: ReadLimits, ros: &Ros2Config, times: &mut Vec<(Phase, i64)>) -> Option<Self> {
        let index = summary_index(path, limits).ok()??;
        let channel = |topic: &str| index.channels.iter().find(|c| c.topic == topic).map(|c| c.id);
        let action_channel = channel(&ros.action_topic)?;
        let holding = |ch: u16| -> BTreeSet<u64> {
            index
                .chunks
                .iter()
                .filter(|c| c.channels.contains(&ch))
                .map(|c| c.offset)
                .collect()
        };
        let mut read = holding(action_channel);
        times.extend(action_times(path, limits, ros, action_channel, &read)?);
        // The first chunk of the camera info: the intrinsics.
        if let Some(first) = channel(&ros.camera_info_topic).and_then(|ch| holding(ch).into_iter().next()) {
            read.insert(first);
        }
        Some(Self { index, read })
    }

    fn select(mut self, windows: &[(i64, i64)]) -> ChunkSelection {
        for c in &self.index.chunks {
            let (from, to) = (c.start_time as i64, c.end_time as i64);
            if windows.iter().any(|&(a, b)| from <= b && to >= a) {
                self.read.insert(c.offset);
            }
        }
        if self.read.len() >= self.index.chunks.len() {
            ChunkSelection::All
        } else {
            ChunkSelection::Only(self.read)
        }
    }
}

/// The phases and stamps of the actions, read from the chunks that hold them; `None` if the read
/// fails (the whole read then reports why).
fn action_times(
    path: &Path,
    limits: ReadLimits,
    ros: &Ros2Config,
    channel: u16,
    chunks: &BTreeSet<u64>,
) -> Option<Vec<(Phase, i64)>> {
    let mut poses = None;
    let mut schemas = std::collections::HashMap::new();
    let mut times = Vec::new();
    let select = ChunkSelection::Only(chunks.clone());
    read_log_selected(path, limits, &select, &mut |event| match event {
        LogEvent::Schema { id, name, .. } => {
            schemas.insert(id, name);
        }
        LogEvent::Channel { channel: c, .. } if c.id == channel => {
            poses = Some(schemas.get(&c.schema_id).is_some_and(|n| n == msgs::POSE_ARRAY));
        }
        LogEvent::Message { header, data, .. } if header.channel_id == channel => {
            let parsed = match poses {
                Some(true) => msgs::PoseArrayMsg::decode(&data)
                    .ok()
                    .and_then(|m| action::from_poses(&m).ok()),
                _ => msgs::decode_string(&data)
                    .ok()
                    .and_then(|text| action::parse(text, &ros.json).ok()),
            };
            if let Some(m) = parsed {
                let log_time = header.log_time.min(i64::MAX as u64) as i64;
                times.push((m.phase, m.stamp_ns.unwrap_or(log_time)));
            }
        }
        _ => {}
    })
    .ok()?;
    Some(times)
}
