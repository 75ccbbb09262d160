//! Which kind of log a file is, from its MCAP header's profile, and the cutter that reads it:
//! ropeline's own logs, or rosbag2 recordings (profile `ros2`).

use std::io::{Read, Seek, SeekFrom};

use mcap::records::op;
use ropeline_schemas::bus::{MCAP_METADATA_NAME, McapTopic};
use std::path::Path;

use crate::cut::{Cutter, Rows};
use crate::reader::{ChunkSelection, LogEvent, ReadLimits};
use crate::report::FileReport;
use crate::ros2::{self, Ros2Cutter};

/// Largest header record read to find the profile; a real one is a few dozen bytes.
const MAX_HEADER_BYTES: u64 = 64 << 10;

/// The profile in the file's MCAP header record, if the file starts with a readable one. Damage
/// here is left to the reader, which reports it; the file is then read as a ropeline log.
pub fn header_profile(path: &Path) -> Option<String> {
    let mut file = std::fs::File::open(path).ok()?;
    let mut head = [0u8; 8 + 9];
    file.read_exact(&mut head).ok()?;
    if head[..8] != mcap::MAGIC[..] || head[8] != mcap::records::op::HEADER {
        return None;
    }
    let len = u64::from_le_bytes(head[9..17].try_into().ok()?);
    if !(4..=MAX_HEADER_BYTES).contains(&len) {
        return None;
    }
    let mut body = vec![0u8; len as usize];
    file.read_exact(&mut body).ok()?;
    let n = u32::from_le_bytes(body[..4].try_into().ok()?) as usize;
    let profile = body.get(4..4usize.checked_add(n)?)?;
    String::from_utf8(profile.to_vec()).ok()
}

/// Whether the file is a rosbag2 recording: its header says `ros2` (ropeline's own logs say so
/// too, their images being ROS 2 messages) and nothing in it is ropeline's: none of ropeline's
/// topics among the channels its summary declares, and no `ropeline` metadata record among the
/// records before its first chunk (where the collector writes it).
pub fn is_rosbag2(path: &Path, config: &crate::IngestConfig) -> bool {
    if header_profile(path).as_deref() != Some(ros2::PROFILE) {
        return false;
    }
    let limits = ReadLimits {
        max_record_bytes: config.max_record_mb.max(1) << 20,
    };
    if let Ok(Some(index)) = crate::reader::summary_index(path, limits)
        && index.channels.iter().any(|c| McapTopic::from_name(&c.topic).is_some())
    {
        return false;
    }
    !ropeline_record_first(path)
}

/// Records looked at before the first chunk for the `ropeline` metadata record.
const RECORDS_BEFORE_DATA: usize = 64;

/// Whether a `ropeline` metadata record comes before the file's first chunk or message.
fn ropeline_record_first(path: &Path) -> bool {
    let Ok(mut file) = std::fs::File::open(path) else {
        return false;
    };
    let mut magic = [0u8; 8];
    if file.read_exact(&mut magic).is_err() {
        return false;
    }
    for _ in 0..RECORDS_BEFORE_DATA {
        let mut head = [0u8; 9];
        if file.read_exact(&mut head).is_err() {
            return false;
        }
        let len = u64::from_le_bytes(head[1..9].try_into().unwrap_or_default());
        match head[0] {
            op::CHUNK | op::MESSAGE | op::DATA_END | op::FOOTER => return false,
            op::METADATA if len <= MAX_HEADER_BYTES => {
                let mut body = vec![0u8; len as usize];
                if file.read_exact(&mut body).is_err() {
                    return false;
                }
                let n = body
                    .get(..4)
                    .map_or(0, |b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize);
                if body.get(4..4 + n) == Some(MCAP_METADATA_NAME.as_bytes()) {
                    return true;
                }
            }
            _ => {
                let Ok(skip) = i64::try_from(len) else { return false };
                if file.seek(SeekFrom::Current(skip)).is_err() {
                    return false;
                }
            }
        }
    }
    false
}

/// The cutter of one file.
pub enum FileCutter<'c> {
    // Boxed: the two cutters differ much in size, and one is made per file.
    Ropeline(Box<Cutter<'c>>),
    Ros2(Box<Ros2Cutter<'c>>),
}

impl<'c> FileCutter<'c> {
    /// The cutter for the file at `path`: a rosbag2 recording's when its header says `ros2`.
    pub fn for_file(
        path: &Path,
        config: &'c crate::IngestConfig,
        hash: String,
        file_name: String,
        report: FileReport,
    ) -> Self {
        if is_rosbag2(path, config) {
            FileCutter::Ros2(Box::new(Ros2Cutter::new(config, hash, file_name, report)))
        } else {
            FileCutter::Ropeline(Box::new(Cutter::new(config, hash, file_name, report)))
        }
    }

    /// The cutter of a bag folder's split files, read one after the other as one recording
    /// ([`ros2::bagdir`]): `hash` is the bag's identity and `folder_name` its folder's name.
    pub fn for_bag(
        config: &'c crate::IngestConfig,
        hash: String,
        folder_name: String,
        report: FileReport,
        parts: Vec<ros2::Part>,
    ) -> Self {
        FileCutter::Ros2(Box::new(Ros2Cutter::new_split(
            config,
            hash,
            folder_name,
            report,
            parts,
            true,
        )))
    }

    /// Reading moves on to the recording's file `part` (0 first).
    pub fn begin_part(&mut self, part: usize) {
        if let FileCutter::Ros2(c) = self {
            c.begin_part(part);
        }
    }

    pub fn on_event(&mut self, event: LogEvent) {
        match self {
            FileCutter::Ropeline(c) => c.on_event(event),
            FileCutter::Ros2(c) => c.on_event(event),
        }
    }

    /// The chunks to decompress of each of the files read in turn: all of a ropeline log; of a
    /// recording, those holding a frame it keeps (see [`ros2::plan`]).
    pub fn chunks_to_read(&self, paths: &[&Path], limits: ReadLimits) -> Vec<ChunkSelection> {
        match self {
            FileCutter::Ropeline(_) => vec![ChunkSelection::All; paths.len()],
            FileCutter::Ros2(c) => ros2::plan::chunks_to_read_all(paths, limits, c.config()),
        }
    }

    pub fn transitions(&self) -> u64 {
        match self {
            FileCutter::Ropeline(c) => c.report.counts.transitions,
            FileCutter::Ros2(c) => c.report().counts.transitions,
        }
    }

    pub fn round(&self) -> u32 {
        match self {
            FileCutter::Ropeline(c) => c.round(),
            FileCutter::Ros2(c) => c.round(),
        }
    }

    pub fn take_batch_if_full(&mut self) -> Option<Rows> {
        match self {
            FileCutter::Ropeline(c) => c.take_batch_if_full(),
            FileCutter::Ros2(c) => c.take_batch_if_full(),
        }
    }

    pub fn finish(self) -> (Rows, FileReport) {
        match self {
            FileCutter::Ropeline(c) => (*c).finish(),
            FileCutter::Ros2(c) => (*c).finish(),
        }
    }
}
