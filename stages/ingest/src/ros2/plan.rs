//! Which chunks of a recording hold a frame ingest keeps. A 30 Hz camera logs ~30 frames a second
//! and a transition keeps two, so most chunks need not be decompressed: the chunks holding the
//! action messages are read first (the chunk index names each chunk's channels), and then only the
//! chunks logged within `frame_latency_s` of an action's start or of its settle time (the chunk
//! index gives each chunk's log-time range), since a frame is logged when it arrives, a little
//! after its stamp. A file without a usable summary, or whose actions cannot be found this way, is
//! read whole.

use std::collections::BTreeSet;
use std::path::Path;

use super::action::{self, Phase};
use super::config::Ros2Config;
use super::msgs;
use crate::reader::{ChunkSelection, LogEvent, ReadLimits, read_log_selected, summary_index};

/// The chunks to decompress for `ros`'s mapping of the recording at `path`.
pub fn chunks_to_read(path: &Path, limits: ReadLimits, ros: &Ros2Config) -> ChunkSelection {
    if ros.read_every_chunk || !ros.unset_keys().is_empty() {
        return ChunkSelection::All;
    }
    let Ok(Some(index)) = summary_index(path, limits) else {
        return ChunkSelection::All;
    };
    let channel = |topic: &str| index.channels.iter().find(|c| c.topic == topic).map(|c| c.id);
    let Some(action_channel) = channel(&ros.action_topic) else {
        return ChunkSelection::All;
    };
    let holding = |ch: u16| -> BTreeSet<u64> {
        index
            .chunks
            .iter()
            .filter(|c| c.channels.contains(&ch))
            .map(|c| c.offset)
            .collect()
    };
    let action_chunks = holding(action_channel);
    let Some(times) = action_times(path, limits, ros, action_channel, &action_chunks) else {
        return ChunkSelection::All;
    };
    let latency = ros.frame_latency_ns();
    let settle = ros.settle_ns();
    let windows: Vec<(i64, i64)> = times
        .iter()
        .map(|&(phase, t)| match phase {
            Phase::Start => (t - latency, t + latency),
            Phase::Done | Phase::Reset => (t + settle - latency, t + settle + latency),
        })
        .collect();
    let mut read = action_chunks;
    // The first chunk of the camera info: the intrinsics.
    if let Some(first) = channel(&ros.camera_info_topic).and_then(|ch| holding(ch).into_iter().next()) {
        read.insert(first);
    }
    for c in &index.chunks {
        let (from, to) = (c.start_time as i64, c.end_time as i64);
        if windows.iter().any(|&(a, b)| from <= b && to >= a) {
            read.insert(c.offset);
        }
    }
    if read.len() >= index.chunks.len() {
        ChunkSelection::All
    } else {
        ChunkSelection::Only(read)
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
