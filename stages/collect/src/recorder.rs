//! MCAP logs: chunked, compressed, indexed files that rotate by size or robot time.
//!
//! Every file starts with the `ropeline` metadata record, declares each topic's schema and channel
//! on first use, and ends with the summary section (schemas, channels, statistics, chunk and
//! metadata indexes). A crash loses at most the chunk being filled: mcap writes every chunk whole,
//! with its message indexes, before starting the next.
//!
//! Every file stands alone: a frame that two back-to-back actions share is sent once, so at
//! rotation the latest camera frame (RGB and depth, the next action's before frame) is written
//! again at the start of the new file. Ingest reads each file by itself (and `--partition` sends
//! consecutive files of one recording to different machines), so without the copy the first
//! transition of every rotated file would name a frame that lies in the previous file.

use std::collections::HashMap;
use std::fs::{File, OpenOptions};
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use ropeline_schemas::bus::{LogMetadata, MCAP_METADATA_NAME, MCAP_PROFILE, McapTopic};

/// Default chunk size: several 240×240 frames per chunk (mcap's default 1 MiB holds one or two).
pub const DEFAULT_CHUNK_BYTES: u64 = 8 << 20;

#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("cannot create log directory {path}: {source}")]
    CreateDir { path: PathBuf, source: std::io::Error },
    #[error("cannot create log file {path}: {source}; check the --out directory is writable")]
    CreateFile { path: PathBuf, source: std::io::Error },
    #[error("writing MCAP log {path} failed: {source}; check free disk space")]
    Write { path: PathBuf, source: mcap::McapError },
}

/// Chunk compression. lz4 writes ~2× faster than zstd (DESIGN.md: ~290 vs ~140 MB/s of frames),
/// which matters more than file size at collection time; zstd suits archival re-compression.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Compression {
    #[default]
    Lz4,
    Zstd,
    None,
}

impl Compression {
    fn to_mcap(self) -> Option<mcap::Compression> {
        match self {
            Compression::Lz4 => Some(mcap::Compression::Lz4),
            Compression::Zstd => Some(mcap::Compression::Zstd),
            Compression::None => None,
        }
    }
}

impl std::str::FromStr for Compression {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "lz4" => Ok(Self::Lz4),
            "zstd" => Ok(Self::Zstd),
            "none" => Ok(Self::None),
            other => Err(format!("unknown compression {other:?}; use lz4, zstd or none")),
        }
    }
}

/// Where and how logs are written.
#[derive(Debug, Clone)]
pub struct RecorderConfig {
    pub dir: PathBuf,
    /// File names are `<prefix>-<nnnnn>.mcap`, numbered from the first free number.
    pub prefix: String,
    pub chunk_bytes: u64,
    pub compression: Compression,
    /// Start a new file once this many message bytes went into the current one.
    pub rotate_bytes: Option<u64>,
    /// Start a new file once the current one spans this much log (robot) time, ns.
    pub rotate_log_ns: Option<u64>,
}

impl RecorderConfig {
    pub fn new(dir: impl Into<PathBuf>, prefix: impl Into<String>) -> Self {
        Self {
            dir: dir.into(),
            prefix: prefix.into(),
            chunk_bytes: DEFAULT_CHUNK_BYTES,
            compression: Compression::default(),
            rotate_bytes: None,
            rotate_log_ns: None,
        }
    }
}

struct OpenLog {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    channels: HashMap<McapTopic, u16>,
    sequences: HashMap<McapTopic, u32>,
    message_bytes: u64,
    first_log_time: Option<u64>,
}

/// The latest message of a camera topic, kept to be written again at the start of the next file.
struct CarriedMessage {
    sequence: u32,
    log_time: u64,
    publish_time: u64,
    data: Vec<u8>,
}

/// The latest camera frame: its RGB image and, once it arrived, its depth image.
#[derive(Default)]
struct CarriedFrame {
    rgb: Option<CarriedMessage>,
    depth: Option<CarriedMessage>,
}

impl CarriedFrame {
    fn slot(&mut self, topic: McapTopic) -> Option<&mut Option<CarriedMessage>> {
        match topic {
            McapTopic::Rgb => Some(&mut self.rgb),
            McapTopic::Depth => Some(&mut self.depth),
            _ => None,
        }
    }

    /// Keeps a copy of `data` if `topic` is a camera topic, reusing the slot's buffer.
    fn keep(&mut self, topic: McapTopic, sequence: u32, log_time: u64, publish_time: u64, data: &[u8]) {
        let Some(slot) = self.slot(topic) else { return };
        let kept = slot.get_or_insert_with(|| CarriedMessage {
            sequence,
            log_time,
            publish_time,
            data: Vec::new(),
        });
        kept.sequence = sequence;
        kept.log_time = log_time;
        kept.publish_time = publish_time;
        kept.data.clear();
        kept.data.extend_from_slice(data);
    }

    /// What to write again, RGB before depth (ingest attaches a depth image to the RGB frame of
    /// its sequence number); a depth image of an older frame than the RGB one is left out.
    fn messages(&self) -> impl Iterator<Item = (McapTopic, &CarriedMessage)> {
        let rgb = self.rgb.as_ref();
        let depth = self
            .depth
            .as_ref()
            .filter(|d| rgb.is_some_and(|r| r.sequence == d.sequence));
        rgb.map(|m| (McapTopic::Rgb, m))
            .into_iter()
            .chain(depth.map(|m| (McapTopic::Depth, m)))
    }
}

/// Writes messages into a rotating series of MCAP files.
pub struct Recorder {
    config: RecorderConfig,
    metadata: LogMetadata,
    next_index: u32,
    open: Option<OpenLog>,
    closed: Vec<PathBuf>,
    /// The latest camera frame, written again at the start of each file opened by rotation.
    carried: CarriedFrame,
}

impl Recorder {
    /// Creates the directory and the first file.
    pub fn create(config: RecorderConfig, metadata: LogMetadata) -> Result<Self, RecordError> {
        std::fs::create_dir_all(&config.dir).map_err(|source| RecordError::CreateDir {
            path: config.dir.clone(),
            source,
        })?;
        let mut recorder = Self {
            config,
            metadata,
            next_index: 0,
            open: None,
            closed: Vec::new(),
            carried: CarriedFrame::default(),
        };
        recorder.open_next()?;
        Ok(recorder)
    }

    /// The file being written.
    pub fn current_path(&self) -> Option<&Path> {
        self.open.as_ref().map(|o| o.path.as_path())
    }

    /// Records one message. `sequence` is the camera frame id for frames; `None` counts per topic.
    pub fn write(
        &mut self,
        topic: McapTopic,
        sequence: Option<u32>,
        log_time: u64,
        publish_time: u64,
        data: &[u8],
    ) -> Result<(), RecordError> {
        if self.open.is_none() {
            self.open_next()?;
            self.write_carried()?;
        }
        let sequence = self.write_message(topic, sequence, log_time, publish_time, data)?;
        self.carried.keep(topic, sequence, log_time, publish_time, data);
        Ok(())
    }

    /// Writes one message into the open file; the sequence number it was given.
    fn write_message(
        &mut self,
        topic: McapTopic,
        sequence: Option<u32>,
        log_time: u64,
        publish_time: u64,
        data: &[u8],
    ) -> Result<u32, RecordError> {
        let Some(log) = self.open.as_mut() else { return Ok(0) };
        let path = log.path.clone();
        let channel_id = channel(log, topic).map_err(|source| RecordError::Write {
            path: path.clone(),
            source,
        })?;
        let counter = log.sequences.entry(topic).or_insert(0);
        let sequence = sequence.unwrap_or(*counter);
        *counter = counter.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence,
            log_time,
            publish_time,
        };
        log.writer
            .write_to_known_channel(&header, data)
            .map_err(|source| RecordError::Write { path, source })?;
        log.message_bytes += data.len() as u64;
        log.first_log_time.get_or_insert(log_time);
        Ok(sequence)
    }

    /// Writes the carried frame at the start of a file opened by rotation, before anything else,
    /// so the file's log times still never go backwards.
    fn write_carried(&mut self) -> Result<(), RecordError> {
        let carried = std::mem::take(&mut self.carried);
        let written = carried.messages().try_for_each(|(topic, m)| {
            self.write_message(topic, Some(m.sequence), m.log_time, m.publish_time, &m.data)
                .map(|_| ())
        });
        self.carried = carried;
        written
    }

    /// Closes the current file if it is over its size or time budget; the next message starts the
    /// next file. Call it between actions, so each action's messages share one file.
    pub fn rotate_if_due(&mut self, log_time: u64) -> Result<Option<PathBuf>, RecordError> {
        let Some(log) = &self.open else { return Ok(None) };
        let over_size = self.config.rotate_bytes.is_some_and(|b| log.message_bytes >= b);
        let span = log.first_log_time.map_or(0, |t0| log_time.saturating_sub(t0));
        let over_time = self.config.rotate_log_ns.is_some_and(|ns| span >= ns);
        if !(over_size || over_time) {
            return Ok(None);
        }
        self.close_current()
    }

    /// Closes the last file properly (summary, indexes, footer) and returns every file written.
    pub fn finish(mut self) -> Result<Vec<PathBuf>, RecordError> {
        self.close_current()?;
        Ok(std::mem::take(&mut self.closed))
    }

    fn close_current(&mut self) -> Result<Option<PathBuf>, RecordError> {
        let Some(mut log) = self.open.take() else {
            return Ok(None);
        };
        log.writer.finish().map_err(|source| RecordError::Write {
            path: log.path.clone(),
            source,
        })?;
        let path = log.path.clone();
        drop(log);
        tracing::info!(path = %path.display(), "closed log file");
        self.closed.push(path.clone());
        Ok(Some(path))
    }

    fn open_next(&mut self) -> Result<(), RecordError> {
        let (path, file) = self.create_free_file()?;
        let options = mcap::WriteOptions::new()
            .profile(MCAP_PROFILE)
            .library(format!("ropeline-collect {}", env!("CARGO_PKG_VERSION")))
            .compression(self.config.compression.to_mcap())
            .chunk_size(Some(self.config.chunk_bytes));
        let werr = |source| RecordError::Write {
            path: path.clone(),
            source,
        };
        let mut writer = options.create(BufWriter::new(file)).map_err(werr)?;
        let metadata = mcap::records::Metadata {
            name: MCAP_METADATA_NAME.to_owned(),
            metadata: self.metadata.to_map(),
        };
        writer.write_metadata(&metadata).map_err(werr)?;
        tracing::info!(path = %path.display(), "opened log file");
        self.open = Some(OpenLog {
            path,
            writer,
            channels: HashMap::new(),
            sequences: HashMap::new(),
            message_bytes: 0,
            first_log_time: None,
        });
        Ok(())
    }

    /// Never overwrites: takes the first `<prefix>-<n>.mcap` that does not exist yet.
    fn create_free_file(&mut self) -> Result<(PathBuf, File), RecordError> {
        loop {
            let path = self
                .config
                .dir
                .join(format!("{}-{:05}.mcap", self.config.prefix, self.next_index));
            self.next_index += 1;
            match OpenOptions::new().write(true).create_new(true).open(&path) {
                Ok(file) => return Ok((path, file)),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
                Err(source) => return Err(RecordError::CreateFile { path, source }),
            }
        }
    }
}

fn channel(log: &mut OpenLog, topic: McapTopic) -> Result<u16, mcap::McapError> {
    if let Some(&id) = log.channels.get(&topic) {
        return Ok(id);
    }
    let (schema_name, schema_encoding, schema_text, message_encoding) = topic.schema();
    let schema_id = log
        .writer
        .add_schema(schema_name, schema_encoding, schema_text.as_bytes())?;
    let id = log
        .writer
        .add_channel(schema_id, topic.name(), message_encoding, &Default::default())?;
    log.channels.insert(topic, id);
    Ok(id)
}

#[cfg(test)]
mod tests {
    use ropeline_schemas::{CameraCalibration, ImageSize};

    use super::*;
    use crate::logread::{LogContents, read_log};

    fn metadata() -> LogMetadata {
        LogMetadata {
            robot: "r".into(),
            rope: "red".into(),
            table: "green".into(),
            robot_seed: 0,
            collector_seed: 0,
            software_version: "test".into(),
            bus_version: 1,
            calibration: CameraCalibration::top_down(ImageSize::new(4, 4), 1.0).unwrap(),
            round: 0,
        }
    }

    /// A recorder that rotates after every message byte: each `rotate_if_due` closes the file.
    fn recorder(dir: &Path) -> Recorder {
        let mut config = RecorderConfig::new(dir, "t");
        config.rotate_bytes = Some(1);
        Recorder::create(config, metadata()).unwrap()
    }

    fn read(files: &[PathBuf]) -> Vec<LogContents> {
        files
            .iter()
            .map(|f| read_log(&std::fs::read(f).unwrap()).unwrap())
            .collect()
    }

    fn topics_and_sequences(log: &LogContents) -> Vec<(McapTopic, u32)> {
        log.messages.iter().map(|m| (m.topic.unwrap(), m.sequence)).collect()
    }

    #[test]
    fn a_rotated_file_starts_with_the_latest_frame_of_the_previous_one() {
        let dir = tempfile::tempdir().unwrap();
        let mut r = recorder(dir.path());
        r.write(McapTopic::Rgb, Some(7), 10, 10, b"rgb7").unwrap();
        r.write(McapTopic::Depth, Some(7), 10, 10, b"depth7").unwrap();
        r.write(McapTopic::ActionResult, None, 20, 20, b"{}").unwrap();
        r.write(McapTopic::Rgb, Some(8), 30, 30, b"rgb8").unwrap();
        r.write(McapTopic::Depth, Some(8), 30, 30, b"depth8").unwrap();
        assert!(r.rotate_if_due(30).unwrap().is_some());
        r.write(McapTopic::ActionRequest, None, 31, 31, b"{}").unwrap();
        let logs = read(&r.finish().unwrap());
        assert_eq!(logs.len(), 2);
        assert_eq!(
            topics_and_sequences(&logs[1]),
            [
                (McapTopic::Rgb, 8),
                (McapTopic::Depth, 8),
                (McapTopic::ActionRequest, 0)
            ]
        );
        let carried = &logs[1].messages[..2];
        assert_eq!((carried[0].data.as_slice(), carried[0].log_time), (&b"rgb8"[..], 30));
        assert_eq!((carried[1].data.as_slice(), carried[1].log_time), (&b"depth8"[..], 30));
        assert_eq!(logs[1].metadata, logs[0].metadata);
    }

    #[test]
    fn a_depth_image_of_an_older_frame_is_not_carried_ahead_of_its_rgb() {
        let dir = tempfile::tempdir().unwrap();
        let mut r = recorder(dir.path());
        r.write(McapTopic::Rgb, Some(7), 10, 10, b"rgb7").unwrap();
        r.write(McapTopic::Depth, Some(7), 10, 10, b"depth7").unwrap();
        r.write(McapTopic::Rgb, Some(8), 30, 30, b"rgb8").unwrap();
        r.rotate_if_due(30).unwrap();
        r.write(McapTopic::Depth, Some(8), 30, 30, b"depth8").unwrap();
        let logs = read(&r.finish().unwrap());
        assert_eq!(
            topics_and_sequences(&logs[1]),
            [(McapTopic::Rgb, 8), (McapTopic::Depth, 8)]
        );
    }

    #[test]
    fn no_file_is_opened_for_the_carried_frame_alone() {
        let dir = tempfile::tempdir().unwrap();
        let mut r = recorder(dir.path());
        r.write(McapTopic::Rgb, Some(1), 10, 10, b"rgb1").unwrap();
        r.rotate_if_due(10).unwrap();
        let files = r.finish().unwrap();
        assert_eq!(files.len(), 1);
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }
}
