//! Streaming MCAP reading that survives damage: the file is framed record by record from a
//! buffered reader (never loaded whole), each chunk is decompressed and CRC-checked on its own, and
//! a chunk that does not read back is reported and skipped while the rest of the file is read.
//!
//! Memory is bounded by the largest record allowed ([`ReadLimits::max_record_bytes`]): one chunk's
//! compressed and decompressed bytes at a time.

use std::borrow::Cow;
use std::fs::File;
use std::io::{BufReader, Read};
use std::path::Path;

use mcap::records::{self, Record, op};

use crate::report::{Damage, DamageKind};

/// Limits on what one record may claim, so a corrupt length cannot make the reader allocate
/// without bound.
#[derive(Debug, Clone, Copy)]
pub struct ReadLimits {
    pub max_record_bytes: u64,
}

/// What the reader hands to its visitor, in file order.
#[derive(Debug)]
pub enum LogEvent<'a> {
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
    Message {
        offset: u64,
        header: records::MessageHeader,
        data: Cow<'a, [u8]>,
    },
    Damage(Damage),
}

impl LogEvent<'_> {
    /// The event without borrows (free for messages from chunks, which are decompressed owned).
    pub fn into_owned(self) -> LogEvent<'static> {
        match self {
            LogEvent::Metadata { offset, metadata } => LogEvent::Metadata { offset, metadata },
            LogEvent::Schema { id, name, encoding } => LogEvent::Schema { id, name, encoding },
            LogEvent::Channel { offset, channel } => LogEvent::Channel { offset, channel },
            LogEvent::Message { offset, header, data } => LogEvent::Message {
                offset,
                header,
                data: Cow::Owned(data.into_owned()),
            },
            LogEvent::Damage(d) => LogEvent::Damage(d),
        }
    }
}

/// How reading ended.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ReadSummary {
    pub bytes_read: u64,
    pub chunks: u64,
    pub chunks_skipped: u64,
    /// The footer was reached (the file was closed properly).
    pub complete: bool,
}

/// Reads `path` from start to end, calling `visit` for every record. Never panics on any input;
/// damage is reported through [`LogEvent::Damage`] and reading goes on where it can.
pub fn read_log(path: &Path, limits: ReadLimits, visit: &mut dyn FnMut(LogEvent<'_>)) -> std::io::Result<ReadSummary> {
    let file = File::open(path)?;
    let len = file.metadata()?.len();
    let mut r = Framer {
        inner: BufReader::with_capacity(1 << 20, file),
        pos: 0,
        len,
    };
    let mut summary = ReadSummary::default();
    if !r.magic(visit)? {
        summary.bytes_read = r.pos;
        return Ok(summary);
    }
    loop {
        let at = r.pos;
        let Some((opcode, body)) = r.record(limits, visit)? else {
            break;
        };
        if opcode == op::FOOTER {
            summary.complete = r.end_magic(visit)?;
            break;
        }
        dispatch(at, opcode, &body, &mut summary, visit);
    }
    summary.bytes_read = r.pos;
    Ok(summary)
}

fn damage(visit: &mut dyn FnMut(LogEvent<'_>), offset: u64, kind: DamageKind, message: String) {
    visit(LogEvent::Damage(Damage { offset, kind, message }));
}

struct Framer {
    inner: BufReader<File>,
    pos: u64,
    len: u64,
}

impl Framer {
    /// Reads up to `buf.len()` bytes; returns how many were read (fewer only at the end of file).
    fn fill(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let mut got = 0;
        while got < buf.len() {
            match self.inner.read(&mut buf[got..])? {
                0 => break,
                n => got += n,
            }
        }
        self.pos += got as u64;
        Ok(got)
    }

    fn magic(&mut self, visit: &mut dyn FnMut(LogEvent<'_>)) -> std::io::Result<bool> {
        let mut magic = [0u8; 8];
        let got = self.fill(&mut magic)?;
        if got < 8 {
            let msg = format!("file is {got} bytes, shorter than the 8-byte MCAP magic: truncated inside the header");
            damage(visit, 0, DamageKind::Truncated, msg);
            return Ok(false);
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
    fn end_magic(&mut self, visit: &mut dyn FnMut(LogEvent<'_>)) -> std::io::Result<bool> {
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

    /// The next record's opcode and body, or `None` at the end of what can be framed.
    fn record(
        &mut self,
        limits: ReadLimits,
        visit: &mut dyn FnMut(LogEvent<'_>),
    ) -> std::io::Result<Option<(u8, Vec<u8>)>> {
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
        if body_len > limits.max_record_bytes && body_len <= remaining {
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
        Ok(Some((opcode, body)))
    }
}

fn dispatch(at: u64, opcode: u8, body: &[u8], summary: &mut ReadSummary, visit: &mut dyn FnMut(LogEvent<'_>)) {
    match mcap::parse_record(opcode, body) {
        Ok(Record::Chunk { header, data }) => {
            summary.chunks += 1;
            if !read_chunk(at, header, &data, visit) {
                summary.chunks_skipped += 1;
            }
        }
        Ok(record) => top_level(at, record, visit),
        Err(e) => {
            let msg = format!("record (opcode 0x{opcode:02x}) does not parse: {e}; skipped");
            damage(visit, at, DamageKind::CorruptRecord, msg);
        }
    }
}

/// Decompresses and checks the whole chunk before handing out any of its records, so a corrupt
/// chunk contributes nothing half-read. Returns whether the chunk was read.
fn read_chunk(at: u64, header: records::ChunkHeader, data: &[u8], visit: &mut dyn FnMut(LogEvent<'_>)) -> bool {
    let records: Result<Vec<Record<'_>>, mcap::McapError> = match mcap::read::ChunkReader::new(header, data) {
        Ok(reader) => reader.collect(),
        Err(e) => Err(e),
    };
    match records {
        Ok(records) => {
            for record in records {
                top_level(at, record, visit);
            }
            true
        }
        Err(e) => {
            let msg = format!("chunk does not read back ({e}): its messages are lost, the rest of the file is read");
            damage(visit, at, DamageKind::CorruptChunk, msg);
            false
        }
    }
}

fn top_level(at: u64, record: Record<'_>, visit: &mut dyn FnMut(LogEvent<'_>)) {
    match record {
        Record::Metadata(metadata) => visit(LogEvent::Metadata { offset: at, metadata }),
        Record::Schema { header, .. } => visit(LogEvent::Schema {
            id: header.id,
            name: header.name,
            encoding: header.encoding,
        }),
        Record::Channel(channel) => visit(LogEvent::Channel { offset: at, channel }),
        Record::Message { header, data } => visit(LogEvent::Message {
            offset: at,
            header,
            data,
        }),
        _ => {}
    }
}
