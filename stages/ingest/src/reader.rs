//! Streaming MCAP reading that survives damage: the file is framed record by record from a
//! buffered reader (never loaded whole), each chunk is decompressed and CRC-checked on its own, and
//! a chunk that does not read back is reported and skipped while the rest of the file is read.
//!
//! When the file was closed properly, its summary section (footer → summary start → chunk and
//! metadata indexes) is read first. A record whose declared length is corrupt (over the limit,
//! past the end of the file, disagreeing with the index, or running over a record the index places
//! further on) is then reported and skipped, and reading resumes at the next record the index
//! knows: the next chunk, an indexed metadata record, the summary or the footer. Without a readable
//! summary (a truncated file) a corrupt length ends the read, which is reported. The schemas and
//! channels the summary repeats are handed out before the data, so a damaged chunk that declared
//! them first costs only its own messages; a metadata record (the calibration) whose header is
//! damaged is read with the length its index gives. Top-level records carry no CRC, so a flipped
//! opcode could turn one into a message: records after the data end are never read as data (the
//! summary is used only through the CRC-checked index), nor is a record where the index places a
//! message index, nor one other than the header right after the magic.
//!
//! Memory is bounded by the largest record allowed ([`ReadLimits::max_record_bytes`]): one chunk's
//! compressed and decompressed bytes at a time (and the summary section, no larger than that).
//! A visitor that keeps a large message (at least 1/64 of its chunk, shared, not copied) keeps
//! its chunk's buffer with it.
//! Records are parsed by [`crate::parse`], which checks every length against the bytes that hold
//! it, and chunks are decompressed with an output limit, never to a size read from the file alone.

use std::collections::{BTreeMap, BTreeSet};
use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::Path;

use bytes::Bytes;
use mcap::records::{self, op};

use crate::parse::{self, Parsed};

use crate::report::{Damage, DamageKind};

/// Limits on what one record may claim, so a corrupt length cannot make the reader allocate
/// without bound.
#[derive(Debug, Clone, Copy)]
pub struct ReadLimits {
    pub max_record_bytes: u64,
}

/// What the reader hands to its visitor, in file order.
#[derive(Debug)]
pub enum LogEvent {
    /// A metadata record and its byte offset.
    Metadata {
        offset: u64,
        metadata: records::Metadata,
    },
    Schema {
        id: u16,
        name: String,
        encoding: String,
    },
    /// A channel and the byte offset of its record (or of the chunk holding it).
    Channel {
        offset: u64,
        channel: records::Channel,
    },
    /// A message; `offset` is the byte offset of the chunk holding it (or of the message record).
    /// A chunk's messages share its decompressed bytes, so handing them to another thread copies
    /// nothing (camera frames are nearly all of a log's bytes).
    Message {
        offset: u64,
        header: records::MessageHeader,
        data: Bytes,
    },
    Damage(Damage),
    /// The messages of a chunk [`read_log_selected`] passed over, from its message index: the
    /// chunk's offset, a channel, and the log times of that channel's messages in it.
    Unread {
        chunk: u64,
        channel: u16,
        log_times: Vec<u64>,
    },
}

/// Which chunks a read decompresses.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub enum ChunkSelection {
    #[default]
    All,
    /// Only the chunks at these offsets; the others are passed over, their messages counted from
    /// their message index records ([`LogEvent::Unread`]).
    Only(BTreeSet<u64>),
}

impl ChunkSelection {
    fn reads(&self, at: u64) -> bool {
        match self {
            ChunkSelection::All => true,
            ChunkSelection::Only(set) => set.contains(&at),
        }
    }
}

/// What a file's summary section says about its chunks and channels, for choosing chunks to read.
#[derive(Debug, Clone, Default)]
pub struct SummaryIndex {
    pub chunks: Vec<parse::ChunkLocation>,
    pub channels: Vec<records::Channel>,
}

/// The summary of a properly closed file (`None` without a readable one).
pub fn summary_index(path: &Path, limits: ReadLimits) -> std::io::Result<Option<SummaryIndex>> {
    let mut file = File::open(path)?;
    let len = file.metadata()?.len();
    let Ok(Some(index)) = Index::load(&mut file, len, limits)? else {
        return Ok(None);
    };
    let channels = index
        .declared
        .iter()
        .filter_map(|(_, d)| match d {
            Declared::Channel(c) => Some(c.clone()),
            Declared::Schema { .. } => None,
        })
        .collect();
    Ok(Some(SummaryIndex {
        chunks: index.chunks,
        channels,
    }))
}

/// How reading ended.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ReadSummary {
    pub bytes_read: u64,
    pub chunks: u64,
    pub chunks_skipped: u64,
    /// Chunks passed over by a [`ChunkSelection`] (not decompressed; not damage).
    pub chunks_not_read: u64,
    /// The footer was reached (the file was closed properly).
    pub complete: bool,
}

/// An I/O error that stopped reading a file part-way (damage in the bytes is not one: it is
/// reported through [`LogEvent::Damage`]).
#[derive(Debug, thiserror::Error)]
#[error("I/O error at offset {offset}: {source}")]
pub struct ReadError {
    /// The first byte of the file that could not be read.
    pub offset: u64,
    #[source]
    pub source: std::io::Error,
}

/// `ROPELINE_FAILPOINT=ingest.read.io_error:<file name>:<offset>` makes reading the file of that
/// name (its last path component) fail with an I/O error at that byte offset, as a failing disk
/// would; for tests of how a run handles it. Only the streaming read fails (hashing and the
/// summary read are unaffected).
pub const IO_ERROR_FAILPOINT: &str = "ingest.read.io_error";

/// `ROPELINE_FAILPOINT=ingest.read.panic:<file name>` makes reading the file of that name panic,
/// as a bug in a decoder would; for tests of the per-file panic boundary.
pub const PANIC_FAILPOINT: &str = "ingest.read.panic";

/// Whether `ROPELINE_FAILPOINT` is `<failpoint>:<file name of path>`.
pub(crate) fn file_failpoint(failpoint: &str, path: &Path) -> bool {
    let value = std::env::var("ROPELINE_FAILPOINT").unwrap_or_default();
    let name = value.strip_prefix(failpoint).and_then(|r| r.strip_prefix(':'));
    name.is_some_and(|n| path.file_name().and_then(|f| f.to_str()) == Some(n))
}

fn failpoint_offset(path: &Path) -> Option<u64> {
    let value = std::env::var("ROPELINE_FAILPOINT").ok()?;
    let rest = value.strip_prefix(IO_ERROR_FAILPOINT)?.strip_prefix(':')?;
    let (name, offset) = rest.rsplit_once(':')?;
    let file_name = path.file_name()?.to_str()?;
    (file_name == name).then(|| offset.parse().ok()).flatten()
}

/// Reads `path` from start to end, calling `visit` for every record. Never panics on any input;
/// damage is reported through [`LogEvent::Damage`] and reading goes on where it can. An I/O error
/// stops the read and is returned with the offset it happened at (the events before it were
/// visited).
pub fn read_log(path: &Path, limits: ReadLimits, visit: &mut dyn FnMut(LogEvent)) -> Result<ReadSummary, ReadError> {
    read_log_selected(path, limits, &ChunkSelection::All, visit)
}

/// [`read_log`], decompressing only the chunks `select` names.
pub fn read_log_selected(
    path: &Path,
    limits: ReadLimits,
    select: &ChunkSelection,
    visit: &mut dyn FnMut(LogEvent),
) -> Result<ReadSummary, ReadError> {
    if file_failpoint(PANIC_FAILPOINT, path) {
        panic!("injected by ROPELINE_FAILPOINT={PANIC_FAILPOINT}");
    }
    let at_start = |source| ReadError { offset: 0, source };
    let mut file = File::open(path).map_err(at_start)?;
    let len = file.metadata().map_err(at_start)?.len();
    let index = match Index::load(&mut file, len, limits) {
        Ok(Ok(index)) => index,
        Ok(Err((offset, why))) => {
            damage(visit, offset, DamageKind::CorruptRecord, why);
            None
        }
        Err(source) => {
            let offset = len.saturating_sub(FOOTER_AND_MAGIC);
            return Err(ReadError { offset, source });
        }
    };
    if let Some(index) = &index {
        declare(index, visit);
    }
    file.seek(SeekFrom::Start(0)).map_err(at_start)?;
    let source = Source {
        file,
        pos: 0,
        fail_at: failpoint_offset(path),
    };
    let mut r = Framer {
        inner: BufReader::with_capacity(1 << 20, source),
        pos: 0,
        len,
        index,
    };
    let mut summary = ReadSummary::default();
    let result = read_records(&mut r, limits, select, &mut summary, visit);
    summary.bytes_read = r.pos;
    match result {
        Ok(()) => Ok(summary),
        Err(source) => Err(ReadError { offset: r.pos, source }),
    }
}

fn read_records(
    r: &mut Framer,
    limits: ReadLimits,
    select: &ChunkSelection,
    summary: &mut ReadSummary,
    visit: &mut dyn FnMut(LogEvent),
) -> std::io::Result<()> {
    if !r.magic(visit)? {
        return Ok(());
    }
    let summary_start = r.index.as_ref().map(|ix| ix.summary_start);
    let mut in_summary = false;
    // The chunk passed over last, while the records after it are its message indexes.
    let mut passed_over = None;
    while let Some((at, opcode, body)) = r.record(limits, summary, visit)? {
        if opcode == op::FOOTER {
            summary.complete = r.end_magic(visit)?;
            break;
        }
        // The summary section is used only through the index, which its CRC checks: read as data,
        // a record there whose opcode a flipped bit changed (a channel into a message) would
        // invent data. It starts after the data end record, or where the footer says.
        in_summary |= opcode == op::DATA_END || summary_start.is_some_and(|s| at >= s);
        if in_summary {
            continue;
        }
        if opcode == op::CHUNK && !select.reads(at) {
            summary.chunks += 1;
            summary.chunks_not_read += 1;
            passed_over = Some(at);
        } else if let (op::MESSAGE_INDEX, Some(chunk)) = (opcode, passed_over) {
            if let Ok((channel, log_times)) = parse::message_index(&body) {
                visit(LogEvent::Unread {
                    chunk,
                    channel,
                    log_times,
                });
            }
        } else {
            passed_over = None;
            dispatch(at, opcode, &body, limits, summary, visit);
        }
    }
    Ok(())
}

fn damage(visit: &mut dyn FnMut(LogEvent), offset: u64, kind: DamageKind, message: String) {
    visit(LogEvent::Damage(Damage::new(offset, kind, message)));
}

/// The file, read through the I/O failpoint.
struct Source {
    file: File,
    pos: u64,
    fail_at: Option<u64>,
}

impl Read for Source {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let buf = match self.fail_at {
            Some(at) if self.pos >= at => {
                return Err(std::io::Error::other(format!(
                    "injected by ROPELINE_FAILPOINT={IO_ERROR_FAILPOINT}"
                )));
            }
            Some(at) => {
                let n = usize::try_from(at - self.pos).unwrap_or(usize::MAX).min(buf.len());
                &mut buf[..n]
            }
            None => buf,
        };
        let n = self.file.read(buf)?;
        self.pos += n as u64;
        Ok(n)
    }
}

impl Seek for Source {
    fn seek(&mut self, to: SeekFrom) -> std::io::Result<u64> {
        self.pos = self.file.seek(to)?;
        Ok(self.pos)
    }
}

/// Footer record (opcode, length, summary start, summary offset start, CRC) and closing magic.
const FOOTER_AND_MAGIC: u64 = 1 + 8 + 20 + 8;

/// What kind of record the summary places at an offset.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Known {
    /// A chunk record of this many bytes (opcode and length prefix included).
    Chunk(u64),
    /// A metadata record of this many bytes.
    Metadata(u64),
    /// The start of the summary section.
    Summary,
    /// The footer record.
    Footer,
}

impl Known {
    fn name(self) -> &'static str {
        match self {
            Known::Chunk(_) => "chunk",
            Known::Metadata(_) => "metadata record",
            Known::Summary => "summary section",
            Known::Footer => "footer",
        }
    }
}

/// Where the summary section says records start: every indexed chunk and metadata record, the
/// summary and the footer. Read once, before the data; only used to resynchronise.
#[derive(Debug)]
struct Index {
    known: BTreeMap<u64, Known>,
    /// The schemas and channels the summary repeats, with their offsets: they are handed out
    /// before the data, so a damaged chunk that first declared them costs only its own messages.
    declared: Placed<Declared>,
    /// Where the chunk indexes place message index records: a record there with another opcode
    /// (a message, say) has a damaged opcode and must not be read as what it claims to be.
    message_indexes: BTreeSet<u64>,
    summary_start: u64,
    /// The chunk indexes, as the summary gives them.
    chunks: Vec<parse::ChunkLocation>,
}

/// What the summary section holds that reading uses.
#[derive(Default)]
struct SummaryRecords {
    entries: Placed<Known>,
    chunks: Vec<parse::ChunkLocation>,
    declared: Placed<Declared>,
    message_indexes: BTreeSet<u64>,
}

#[derive(Debug)]
enum Declared {
    Schema { id: u16, name: String, encoding: String },
    Channel(records::Channel),
}

/// Records placed at file offsets.
type Placed<T> = Vec<(u64, T)>;

/// The summary section's records ingest uses: where the chunk and metadata indexes place
/// records (offset, kind), and the schemas and channels it repeats. Framing stops at the first
/// record that does not fit; a record that does not parse is left out.
fn summary_records(summary: &[u8], base: u64) -> SummaryRecords {
    let mut out = SummaryRecords::default();
    let mut p = 0usize;
    while let Some(head) = summary.get(p..p + 9) {
        let opcode = head[0];
        let body_len = u64::from_le_bytes(head[1..9].try_into().unwrap_or_default());
        let Some(body) = usize::try_from(body_len)
            .ok()
            .and_then(|n| (p + 9).checked_add(n))
            .and_then(|end| summary.get(p + 9..end))
        else {
            break;
        };
        let at = base + p as u64;
        match opcode {
            op::CHUNK_INDEX => {
                if let Ok(c) = parse::chunk_index_location(body) {
                    out.entries.push((c.offset, Known::Chunk(c.length)));
                    out.message_indexes.extend(c.message_indexes.iter().copied());
                    out.chunks.push(c);
                }
            }
            op::METADATA_INDEX => out
                .entries
                .extend(parse::metadata_index_location(body).map(|(o, n)| (o, Known::Metadata(n)))),
            _ => match parse::record(opcode, body) {
                Ok(Parsed::Schema { id, name, encoding }) => {
                    out.declared.push((at, Declared::Schema { id, name, encoding }))
                }
                Ok(Parsed::Channel(c)) => out.declared.push((at, Declared::Channel(c))),
                _ => {}
            },
        }
        p += 9 + body.len();
    }
    // A channel names its schema by id, so every schema goes first.
    out.declared.sort_by_key(|(_, d)| matches!(d, Declared::Channel(_)));
    out
}

type Loaded = Result<Option<Index>, (u64, String)>;

impl Index {
    /// The index of a properly closed file; `Ok(None)` without a footer or summary (a truncated
    /// file, or one written without a summary), `Err` (offset, why) for a damaged summary.
    fn load(file: &mut File, len: u64, limits: ReadLimits) -> std::io::Result<Loaded> {
        if len < 8 + FOOTER_AND_MAGIC {
            return Ok(Ok(None));
        }
        let footer_at = len - FOOTER_AND_MAGIC;
        let mut footer = [0u8; FOOTER_AND_MAGIC as usize];
        file.seek(SeekFrom::Start(footer_at))?;
        file.read_exact(&mut footer)?;
        let u64_at = |i: usize| u64::from_le_bytes(footer[i..i + 8].try_into().unwrap_or_default());
        if footer[29..] != mcap::MAGIC[..] || footer[0] != op::FOOTER || u64_at(1) != 20 {
            return Ok(Ok(None));
        }
        let summary_start = u64_at(9);
        let crc = u32::from_le_bytes(footer[25..29].try_into().unwrap_or_default());
        if summary_start == 0 {
            return Ok(Ok(None));
        }
        if summary_start < 8 || summary_start > footer_at {
            let why =
                format!("the footer puts the summary at offset {summary_start}, outside the file: it is not used");
            return Ok(Err((footer_at, why)));
        }
        let summary_len = footer_at - summary_start;
        if summary_len > limits.max_record_bytes {
            let why = format!(
                "summary section of {summary_len} bytes is over the {} byte limit: it is not used to resynchronise after damage",
                limits.max_record_bytes
            );
            return Ok(Err((summary_start, why)));
        }
        let mut summary = vec![0u8; summary_len as usize];
        file.seek(SeekFrom::Start(summary_start))?;
        file.read_exact(&mut summary)?;
        if crc != 0 && parse::crc32(parse::crc32(0, &summary), &footer[..25]) != crc {
            let why =
                "summary section fails its CRC: its indexes are not used to resynchronise after damage".to_string();
            return Ok(Err((summary_start, why)));
        }
        let SummaryRecords {
            mut entries,
            chunks,
            declared,
            message_indexes,
        } = summary_records(&summary, summary_start);
        // Only records that fit the data section and do not overlap each other are trusted.
        entries.sort_by_key(|&(at, _)| at);
        let mut known = BTreeMap::new();
        let mut data_end = 8u64;
        for (at, kind) in entries {
            let (Known::Chunk(n) | Known::Metadata(n)) = kind else {
                continue;
            };
            let fits = n >= 9 && at >= data_end && at.checked_add(n).is_some_and(|end| end <= summary_start);
            if fits {
                known.insert(at, kind);
                data_end = at + n;
            }
        }
        known.insert(summary_start, Known::Summary);
        known.insert(footer_at, Known::Footer);
        Ok(Ok(Some(Index {
            known,
            declared,
            message_indexes,
            summary_start,
            chunks,
        })))
    }

    /// What is wrong with a record at `at` that declares `body_len` bytes, if the index says
    /// anything is.
    fn check(&self, at: u64, opcode: u8, body_len: u64) -> Option<String> {
        let end = at.saturating_add(9).saturating_add(body_len);
        if self.message_indexes.contains(&at) && opcode != op::MESSAGE_INDEX {
            return Some(format!(
                "the summary places a message index here, but the record has opcode 0x{opcode:02x}"
            ));
        }
        match self.known.get(&at).copied() {
            Some(known @ (Known::Chunk(n) | Known::Metadata(n))) => {
                let expected = if matches!(known, Known::Chunk(_)) {
                    op::CHUNK
                } else {
                    op::METADATA
                };
                let kind = known.name();
                if opcode != expected {
                    return Some(format!(
                        "the summary indexes a {kind} here, but the record has opcode 0x{opcode:02x}"
                    ));
                }
                if end != at.saturating_add(n) {
                    return Some(format!(
                        "{kind} claims {body_len} bytes, the summary's index says {}",
                        n.saturating_sub(9)
                    ));
                }
            }
            Some(Known::Footer) if opcode != op::FOOTER => {
                return Some(format!(
                    "the footer should be here, but the record has opcode 0x{opcode:02x}"
                ));
            }
            _ => {}
        }
        let (&next, &kind) = self.known.range(at + 1..).next()?;
        (end > next).then(|| {
            format!(
                "record (opcode 0x{opcode:02x}) claims {body_len} bytes, running over the {} the summary places at offset {next}",
                kind.name()
            )
        })
    }

    /// The first record the index knows after `at`.
    fn next_after(&self, at: u64) -> Option<(u64, Known)> {
        self.known.range(at.saturating_add(1)..).next().map(|(&o, &k)| (o, k))
    }

    /// Indexed chunks starting in `from..to`.
    fn chunks_in(&self, from: u64, to: u64) -> u64 {
        self.known
            .range(from..to)
            .filter(|(_, k)| matches!(k, Known::Chunk(_)))
            .count() as u64
    }
}

struct Framer {
    inner: BufReader<Source>,
    pos: u64,
    len: u64,
    index: Option<Index>,
}

impl Framer {
    /// Reads up to `buf.len()` bytes; returns how many were read (fewer only at the end of file).
    fn fill(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let mut got = 0;
        while got < buf.len() {
            match self.inner.read(&mut buf[got..]) {
                Ok(0) => break,
                Ok(n) => {
                    got += n;
                    self.pos += n as u64;
                }
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(e),
            }
        }
        Ok(got)
    }

    /// Handles a record at `at` whose length is corrupt (`why`): with an index, reports the
    /// skipped bytes and moves to the next record it knows (returns true); without, reports that
    /// reading stops here (returns false).
    fn resync(
        &mut self,
        at: u64,
        why: String,
        summary: &mut ReadSummary,
        visit: &mut dyn FnMut(LogEvent),
    ) -> std::io::Result<bool> {
        let Some((to, kind)) = self.index.as_ref().and_then(|ix| ix.next_after(at)) else {
            return Ok(false);
        };
        let lost = self.index.as_ref().map_or(0, |ix| ix.chunks_in(at, to));
        summary.chunks += lost;
        summary.chunks_skipped += lost;
        let msg = format!(
            "{why}: the record header is corrupt; skipped bytes {at}..{to} ({} bytes, {lost} indexed chunk{} lost) and resumed at the {} the summary places at offset {to}",
            to - at,
            if lost == 1 { "" } else { "s" },
            kind.name()
        );
        damage(visit, at, DamageKind::CorruptRecord, msg);
        self.inner.seek(SeekFrom::Start(to))?;
        self.pos = to;
        Ok(true)
    }

    /// The body of the metadata record the index places at `at`, whose own header is damaged
    /// (`why`), read with the index's length. The metadata record is the file's one copy of the
    /// calibration, without which no message can be used, so it is worth trusting the index for.
    fn metadata_by_index(
        &mut self,
        at: u64,
        why: &str,
        visit: &mut dyn FnMut(LogEvent),
    ) -> std::io::Result<Option<Vec<u8>>> {
        let Some(Known::Metadata(n)) = self.index.as_ref().and_then(|ix| ix.known.get(&at).copied()) else {
            return Ok(None);
        };
        let mut body = vec![0u8; (n - 9) as usize];
        if self.fill(&mut body)? != body.len() {
            return Ok(None);
        }
        let msg = format!(
            "{why}: the metadata record's header is corrupt; read it with the {} bytes the summary's metadata index gives",
            n - 9
        );
        damage(visit, at, DamageKind::CorruptRecord, msg);
        Ok(Some(body))
    }

    fn magic(&mut self, visit: &mut dyn FnMut(LogEvent)) -> std::io::Result<bool> {
        let mut magic = [0u8; 8];
        let got = self.fill(&mut magic)?;
        if got < 8 {
            let msg = format!("file is {got} bytes, shorter than the 8-byte MCAP magic: truncated inside the header");
            damage(visit, 0, DamageKind::Truncated, msg);
            return Ok(false);
        }
        let flipped: u32 = magic.iter().zip(mcap::MAGIC).map(|(a, b)| (a ^ b).count_ones()).sum();
        if (1..=2).contains(&flipped) {
            // No other format starts a bit or two away from MCAP's magic: a damaged MCAP file.
            let msg = format!("the opening MCAP magic has {flipped} flipped bit(s): read as an MCAP file");
            damage(visit, 0, DamageKind::CorruptRecord, msg);
            return Ok(true);
        }
        if magic != mcap::MAGIC {
            damage(
                visit,
                0,
                DamageKind::NotMcap,
                "file does not start with the MCAP magic; is it an MCAP log?".into(),
            );
            return Ok(false);
        }
        Ok(true)
    }

    /// Checks the closing magic after the footer.
    fn end_magic(&mut self, visit: &mut dyn FnMut(LogEvent)) -> std::io::Result<bool> {
        let at = self.pos;
        let mut magic = [0u8; 8];
        let got = self.fill(&mut magic)?;
        if got < 8 || magic != mcap::MAGIC {
            let msg =
                format!("file ends inside its closing magic ({got} of 8 bytes match): the data before it was read");
            damage(visit, at, DamageKind::Truncated, msg);
            return Ok(false);
        }
        Ok(true)
    }

    /// The next record's offset, opcode and body, or `None` at the end of what can be framed.
    fn record(
        &mut self,
        limits: ReadLimits,
        summary: &mut ReadSummary,
        visit: &mut dyn FnMut(LogEvent),
    ) -> std::io::Result<Option<(u64, u8, Vec<u8>)>> {
        loop {
            let at = self.pos;
            let mut head = [0u8; 9];
            let got = self.fill(&mut head)?;
            if got == 0 {
                let msg = "file ends without a footer (not closed properly): every complete record before it was read";
                damage(visit, at, DamageKind::Truncated, msg.into());
                return Ok(None);
            }
            if got < 9 {
                damage(
                    visit,
                    at,
                    DamageKind::Truncated,
                    format!("file ends inside a record header ({got} of 9 bytes)"),
                );
                return Ok(None);
            }
            let opcode = head[0];
            let body_len = u64::from_le_bytes(head[1..9].try_into().unwrap_or_default());
            let remaining = self.len.saturating_sub(self.pos);
            let over_limit = body_len > limits.max_record_bytes;
            if self.index.is_some() {
                // The file was closed properly: a length that does not fit is corruption, not truncation.
                let why = if over_limit {
                    Some(format!(
                        "record (opcode 0x{opcode:02x}) claims {body_len} bytes, over the {} byte limit (raise [ingest] max_record_mb if the file is sound)",
                        limits.max_record_bytes
                    ))
                } else if body_len > remaining {
                    Some(format!(
                        "record (opcode 0x{opcode:02x}) claims {body_len} bytes, {remaining} are left in the file"
                    ))
                } else {
                    self.index.as_ref().and_then(|ix| ix.check(at, opcode, body_len))
                };
                if let Some(why) = why {
                    if let Some(body) = self.metadata_by_index(at, &why, visit)? {
                        return Ok(Some((at, op::METADATA, body)));
                    }
                    if self.resync(at, why.clone(), summary, visit)? {
                        continue;
                    }
                    let msg = format!(
                        "{why}: the record header is corrupt and the summary knows no later record; the rest of the file is not read"
                    );
                    damage(visit, at, DamageKind::CorruptRecord, msg);
                    return Ok(None);
                }
            }
            if over_limit && body_len <= remaining {
                let msg = format!(
                    "record (opcode 0x{opcode:02x}) claims {body_len} bytes, over the {} byte limit; raise [ingest] max_record_mb if the file is sound",
                    limits.max_record_bytes
                );
                damage(visit, at, DamageKind::CorruptRecord, msg);
                return Ok(None);
            }
            if body_len > remaining {
                let msg = format!(
                    "file ends inside a record (opcode 0x{opcode:02x}): {body_len} bytes declared, {remaining} left; the record is lost"
                );
                damage(visit, at, DamageKind::Truncated, msg);
                return Ok(None);
            }
            let mut body = vec![0u8; body_len as usize];
            let got = self.fill(&mut body)?;
            if got as u64 != body_len {
                damage(
                    visit,
                    at,
                    DamageKind::Truncated,
                    format!("file ends inside a record: {got} of {body_len} bytes"),
                );
                return Ok(None);
            }
            if at == 8 && opcode != op::HEADER {
                let msg = format!(
                    "the record after the magic must be the header (opcode 0x01), this one has opcode 0x{opcode:02x}: its opcode is damaged; skipped"
                );
                damage(visit, at, DamageKind::CorruptRecord, msg);
                continue;
            }
            return Ok(Some((at, opcode, body)));
        }
    }
}

/// Hands out the schemas and channels the summary repeats.
fn declare(index: &Index, visit: &mut dyn FnMut(LogEvent)) {
    for (offset, d) in &index.declared {
        visit(match d {
            Declared::Schema { id, name, encoding } => LogEvent::Schema {
                id: *id,
                name: name.clone(),
                encoding: encoding.clone(),
            },
            Declared::Channel(channel) => LogEvent::Channel {
                offset: *offset,
                channel: channel.clone(),
            },
        });
    }
}

fn dispatch(
    at: u64,
    opcode: u8,
    body: &[u8],
    limits: ReadLimits,
    summary: &mut ReadSummary,
    visit: &mut dyn FnMut(LogEvent),
) {
    if opcode == op::CHUNK {
        summary.chunks += 1;
        if !read_chunk(at, body, limits, visit) {
            summary.chunks_skipped += 1;
        }
        return;
    }
    match parse::record(opcode, body) {
        Ok(record) => top_level(at, record, None, visit),
        Err(e) => {
            let msg = format!("record (opcode 0x{opcode:02x}) does not parse: {e}; skipped");
            damage(visit, at, DamageKind::CorruptRecord, msg);
        }
    }
}

/// Decompresses and checks the whole chunk, and parses all its records, before handing out any
/// of them, so a corrupt chunk contributes nothing half-read. Returns whether the chunk was read.
fn read_chunk(at: u64, body: &[u8], limits: ReadLimits, visit: &mut dyn FnMut(LogEvent)) -> bool {
    let records = parse::chunk_records(body, limits.max_record_bytes).and_then(|bytes| {
        let chunk = Bytes::from(bytes);
        let parsed: Result<Vec<Parsed<'_>>, parse::ParseError> = parse::split_records(&chunk)?
            .into_iter()
            .map(|(opcode, body)| parse::record(opcode, body))
            .collect();
        parsed.map(|records| {
            for record in records {
                top_level(at, record, Some(&chunk), visit);
            }
        })
    });
    match records {
        Ok(()) => true,
        Err(e) => {
            let msg = format!("chunk does not read back ({e}): its messages are lost, the rest of the file is read");
            damage(visit, at, DamageKind::CorruptChunk, msg);
            false
        }
    }
}

/// A message at least this fraction of its chunk (a camera frame) is handed out as a slice of the
/// chunk's buffer; a smaller one is copied, so that a message kept for long (a frame in the cut's
/// window) pins at most this many times its own bytes. The collector's 8 MiB chunks hold about 20
/// frames of 240×240.
const SHARE_RATIO: usize = 64;

/// Hands `record` to `visit`; a large message's bytes are shared out of `chunk` when it came from
/// one.
fn top_level(at: u64, record: Parsed<'_>, chunk: Option<&Bytes>, visit: &mut dyn FnMut(LogEvent)) {
    match record {
        Parsed::Metadata(metadata) => visit(LogEvent::Metadata { offset: at, metadata }),
        Parsed::Schema { id, name, encoding } => visit(LogEvent::Schema { id, name, encoding }),
        Parsed::Channel(channel) => visit(LogEvent::Channel { offset: at, channel }),
        Parsed::Message { header, data } => visit(LogEvent::Message {
            offset: at,
            header,
            data: match chunk {
                Some(c) if data.len().saturating_mul(SHARE_RATIO) >= c.len() => c.slice_ref(data),
                _ => Bytes::copy_from_slice(data),
            },
        }),
        Parsed::Other => {}
    }
}
