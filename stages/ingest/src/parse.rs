//! Bounded parsing of the MCAP records ingest reads, and of chunks.
//!
//! Every length read from the file is checked against the bytes that hold it before anything is
//! allocated for it: the mcap crate's parsers reserve whatever a string length says, and its chunk
//! reader allocates whatever a chunk's uncompressed size says, so one flipped bit in either could
//! abort the process. A chunk is decompressed with an output limit (its declared size, itself
//! bounded by the record limit and by how far the codec can expand its compressed bytes) and
//! grows only with the bytes the codec actually produces.

use std::collections::BTreeMap;
use std::io::Read;

use mcap::records::{self, op};

use crate::lz4_frame::{self, FrameChecksum, FrameError};

/// How far lz4 can expand its input: a match token of one byte copies at most about 255 bytes.
const LZ4_MAX_RATIO: u64 = 256;
/// How far zstd can expand its input: an RLE block of 4 bytes yields at most a 128 KiB block.
const ZSTD_MAX_RATIO: u64 = 32 * 1024;
/// Frame headers and trailers the ratios above do not cover.
const CODEC_SLACK: u64 = 64 << 10;
/// Output reserved before decompressing: the declared size where it is within this many times the
/// compressed size (true of camera logs: frames of a rope on a plain table compress about 50×,
/// and growing the output by doubling from less copied a tenth of ingest's time), else this much;
/// the rest grows with what the codec actually produces, so a size field that lies costs no more
/// memory than this multiple of the bytes actually read.
const LIKELY_RATIO: u64 = 64;
const INITIAL_OUTPUT: u64 = 1 << 20;

/// Why a record or chunk cannot be read. The reader reports it as damage at the record's offset
/// in the file, saying what is lost and that the rest is read.
#[derive(Debug, thiserror::Error)]
pub enum ParseError {
    #[error("{what} claims {claims} bytes, {left} are left")]
    TooLong {
        what: &'static str,
        claims: u64,
        left: usize,
    },
    #[error("{what} is not UTF-8")]
    NotUtf8 { what: &'static str },
    #[error("{what} has a key twice")]
    DuplicateKey { what: &'static str },
    #[error(
        "chunk claims {declared} bytes uncompressed, over the {limit} byte limit (raise [ingest] max_record_mb if the file is sound)"
    )]
    OverLimit { declared: u64, limit: u64 },
    #[error("chunk compression {0:?} is not supported (lz4, zstd or none)")]
    UnsupportedCompression(String),
    #[error(
        "chunk claims {declared} bytes uncompressed from {compressed} {codec} bytes, more than the codec can produce: the size field is corrupt"
    )]
    BeyondCodec {
        declared: u64,
        compressed: u64,
        codec: String,
    },
    #[error("{codec} data does not decompress: {source}")]
    Decompress {
        codec: &'static str,
        source: std::io::Error,
    },
    #[error("{codec} data decompresses to {got} bytes, the chunk header says {declared}")]
    SizeMismatch {
        codec: &'static str,
        got: String,
        declared: u64,
    },
    #[error("chunk fails its CRC (saved {saved:#010x}, computed {computed:#010x})")]
    Crc { saved: u32, computed: u32 },
    #[error("record at byte {at} of the chunk (opcode 0x{opcode:02x}): {source}")]
    InChunk {
        at: usize,
        opcode: u8,
        source: Box<ParseError>,
    },
}

/// A record ingest uses, borrowing from the bytes it was parsed from.
#[derive(Debug)]
pub enum Parsed<'a> {
    Schema {
        id: u16,
        name: String,
        encoding: String,
    },
    Channel(records::Channel),
    Message {
        header: records::MessageHeader,
        data: &'a [u8],
    },
    Metadata(records::Metadata),
    /// A record ingest does not read (indexes, statistics, attachments, unknown opcodes).
    Other,
}

/// Parses a record body of one of the kinds ingest reads; other opcodes are not parsed at all.
/// The error says what does not fit.
pub fn record(opcode: u8, body: &[u8]) -> Result<Parsed<'_>, ParseError> {
    let mut c = Cursor { buf: body, pos: 0 };
    let parsed = match opcode {
        op::SCHEMA => {
            let id = c.u16()?;
            let name = c.string("schema name")?;
            let encoding = c.string("schema encoding")?;
            let len = c.u32()?;
            c.bytes(u64::from(len), "schema data")?;
            Parsed::Schema { id, name, encoding }
        }
        op::CHANNEL => Parsed::Channel(records::Channel {
            id: c.u16()?,
            schema_id: c.u16()?,
            topic: c.string("channel topic")?,
            message_encoding: c.string("channel message encoding")?,
            metadata: c.string_map("channel metadata")?,
        }),
        op::MESSAGE => Parsed::Message {
            header: records::MessageHeader {
                channel_id: c.u16()?,
                sequence: c.u32()?,
                log_time: c.u64()?,
                publish_time: c.u64()?,
            },
            data: c.rest(),
        },
        op::METADATA => Parsed::Metadata(records::Metadata {
            name: c.string("metadata name")?,
            metadata: c.string_map("metadata map")?,
        }),
        _ => Parsed::Other,
    };
    Ok(parsed)
}

/// What a chunk index (in the summary) says about where its records are.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChunkLocation {
    /// Log times of the chunk's first and last messages.
    pub start_time: u64,
    pub end_time: u64,
    pub offset: u64,
    /// The chunk record's length, opcode and length prefix included.
    pub length: u64,
    /// The channels that have messages in it.
    pub channels: Vec<u16>,
    /// Where the chunk's message index records are.
    pub message_indexes: Vec<u64>,
}

pub fn chunk_index_location(body: &[u8]) -> Result<ChunkLocation, ParseError> {
    let mut c = Cursor { buf: body, pos: 0 };
    let (start_time, end_time) = (c.u64()?, c.u64()?);
    let (offset, length) = (c.u64()?, c.u64()?);
    let len = c.u32()?;
    let mut map = Cursor {
        buf: c.bytes(u64::from(len), "message index offsets")?,
        pos: 0,
    };
    let (mut channels, mut message_indexes) = (Vec::new(), Vec::new());
    while map.pos < map.buf.len() {
        channels.push(map.u16()?);
        message_indexes.push(map.u64()?);
    }
    Ok(ChunkLocation {
        start_time,
        end_time,
        offset,
        length,
        channels,
        message_indexes,
    })
}

/// A message index record: its channel and its messages' log times (each entry is a log time and
/// an offset into the chunk, 16 bytes; the count is bounded by the record's bytes).
pub fn message_index(body: &[u8]) -> Result<(u16, Vec<u64>), ParseError> {
    let mut c = Cursor { buf: body, pos: 0 };
    let channel = c.u16()?;
    let len = c.u32()?;
    let mut entries = Cursor {
        buf: c.bytes(u64::from(len), "message index entries")?,
        pos: 0,
    };
    let mut times = Vec::with_capacity(entries.buf.len() / 16);
    while entries.pos + 16 <= entries.buf.len() {
        times.push(entries.u64()?);
        entries.u64()?;
    }
    Ok((channel, times))
}

/// The fields of a metadata index that locate its record: (offset, record length).
pub fn metadata_index_location(body: &[u8]) -> Result<(u64, u64), ParseError> {
    let mut c = Cursor { buf: body, pos: 0 };
    Ok((c.u64()?, c.u64()?))
}

/// A chunk record's body, split into what decoding it needs.
struct ChunkBody<'a> {
    uncompressed_size: u64,
    crc: u32,
    compression: String,
    data: &'a [u8],
}

fn chunk_body(body: &[u8]) -> Result<ChunkBody<'_>, ParseError> {
    let mut c = Cursor { buf: body, pos: 0 };
    c.bytes(16, "chunk start and end times")?;
    let uncompressed_size = c.u64()?;
    let crc = c.u32()?;
    let compression = c.string("chunk compression")?;
    let compressed_size = c.u64()?;
    let data = c.bytes(compressed_size, "chunk records")?;
    Ok(ChunkBody {
        uncompressed_size,
        crc,
        compression,
        data,
    })
}

/// Decompresses a chunk record's body and checks its CRC: its records' bytes, or why the chunk
/// cannot be read. Never allocates more than the chunk's declared size, which must be within
/// `max_bytes` and within what its codec can make of its compressed bytes.
pub fn chunk_records(body: &[u8], max_bytes: u64) -> Result<Vec<u8>, ParseError> {
    let chunk = chunk_body(body)?;
    let declared = chunk.uncompressed_size;
    let compressed = chunk.data.len() as u64;
    if declared > max_bytes {
        return Err(ParseError::OverLimit {
            declared,
            limit: max_bytes,
        });
    }
    let ratio = match chunk.compression.as_str() {
        "" => 1,
        "lz4" => LZ4_MAX_RATIO,
        "zstd" => ZSTD_MAX_RATIO,
        other => return Err(ParseError::UnsupportedCompression(other.to_string())),
    };
    let can_be = compressed
        .saturating_mul(ratio)
        .saturating_add(if ratio == 1 { 0 } else { CODEC_SLACK });
    if declared > can_be {
        let codec = match chunk.compression.as_str() {
            "" => "uncompressed".to_string(),
            c => c.to_string(),
        };
        return Err(ParseError::BeyondCodec {
            declared,
            compressed,
            codec,
        });
    }
    let out = match chunk.compression.as_str() {
        "" => chunk.data.to_vec(),
        "lz4" => {
            // The chunk's CRC, checked below, covers the bytes the frame's checksum would.
            let checksum = if chunk.crc != 0 {
                FrameChecksum::Skip
            } else {
                FrameChecksum::Verify
            };
            let limit = declared.saturating_add(1);
            let out = match lz4_frame::decompress(chunk.data, limit, likely_output(compressed), checksum) {
                Ok(out) => out,
                Err(FrameError::Longer { .. }) => {
                    return Err(ParseError::SizeMismatch {
                        codec: "lz4",
                        got: format!("more than {declared}"),
                        declared,
                    });
                }
                Err(e) => {
                    return Err(ParseError::Decompress {
                        codec: "lz4",
                        source: std::io::Error::other(e),
                    });
                }
            };
            exactly_declared(out, declared, "lz4")?
        }
        _ => {
            let decoder = zstd::stream::read::Decoder::with_buffer(chunk.data)
                .map_err(|source| ParseError::Decompress { codec: "zstd", source })?;
            inflate(decoder, declared, compressed, "zstd")?
        }
    };
    let crc = crc32(0, &out);
    if chunk.crc != 0 && crc != chunk.crc {
        return Err(ParseError::Crc {
            saved: chunk.crc,
            computed: crc,
        });
    }
    Ok(out)
}

/// Reads at most `declared + 1` bytes out of `decoder`, so a stream longer than its header says
/// is caught without decoding all of it.
fn inflate(decoder: impl Read, declared: u64, compressed: u64, codec: &'static str) -> Result<Vec<u8>, ParseError> {
    // One byte more than declared, so that reading past the end does not reallocate.
    let mut out = Vec::with_capacity(declared.saturating_add(1).min(likely_output(compressed)) as usize);
    decoder
        .take(declared.saturating_add(1))
        .read_to_end(&mut out)
        .map_err(|source| ParseError::Decompress { codec, source })?;
    exactly_declared(out, declared, codec)
}

fn likely_output(compressed: u64) -> u64 {
    compressed.saturating_mul(LIKELY_RATIO).max(INITIAL_OUTPUT)
}

fn exactly_declared(out: Vec<u8>, declared: u64, codec: &'static str) -> Result<Vec<u8>, ParseError> {
    if out.len() as u64 != declared {
        let got = if out.len() as u64 > declared {
            format!("more than {declared}")
        } else {
            out.len().to_string()
        };
        return Err(ParseError::SizeMismatch { codec, got, declared });
    }
    Ok(out)
}

/// CRC-32 (IEEE), as MCAP uses, continued from `crc`.
pub fn crc32(crc: u32, bytes: &[u8]) -> u32 {
    let mut hasher = crc32fast::Hasher::new_with_initial(crc);
    hasher.update(bytes);
    hasher.finalize()
}

/// Splits a chunk's decompressed bytes into (opcode, body) records; the error names the offset
/// inside the chunk where framing fails.
pub fn split_records(buf: &[u8]) -> Result<Vec<(u8, &[u8])>, ParseError> {
    let mut out = Vec::new();
    let mut c = Cursor { buf, pos: 0 };
    while c.pos < buf.len() {
        let at = c.pos;
        let opcode = c.bytes(1, "record opcode")?[0];
        let len = c.u64()?;
        let body = c.bytes(len, "record body").map_err(|e| ParseError::InChunk {
            at,
            opcode,
            source: Box::new(e),
        })?;
        out.push((opcode, body));
    }
    Ok(out)
}

/// Reads little-endian fields; every read is checked against the bytes left.
struct Cursor<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Cursor<'a> {
    fn bytes(&mut self, n: u64, what: &'static str) -> Result<&'a [u8], ParseError> {
        let left = self.buf.len() - self.pos;
        let n = usize::try_from(n)
            .ok()
            .filter(|&n| n <= left)
            .ok_or(ParseError::TooLong { what, claims: n, left })?;
        let out = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(out)
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], ParseError> {
        let b = self.bytes(N as u64, "a fixed-size field")?;
        Ok(b.try_into().unwrap_or([0; N]))
    }

    fn u16(&mut self) -> Result<u16, ParseError> {
        self.array().map(u16::from_le_bytes)
    }

    fn u32(&mut self) -> Result<u32, ParseError> {
        self.array().map(u32::from_le_bytes)
    }

    fn u64(&mut self) -> Result<u64, ParseError> {
        self.array().map(u64::from_le_bytes)
    }

    fn string(&mut self, what: &'static str) -> Result<String, ParseError> {
        let len = self.u32()?;
        let b = self.bytes(u64::from(len), what)?;
        String::from_utf8(b.to_vec()).map_err(|_| ParseError::NotUtf8 { what })
    }

    fn string_map(&mut self, what: &'static str) -> Result<BTreeMap<String, String>, ParseError> {
        let len = self.u32()?;
        let mut c = Cursor {
            buf: self.bytes(u64::from(len), what)?,
            pos: 0,
        };
        let mut map = BTreeMap::new();
        while c.pos < c.buf.len() {
            let k = c.string(what)?;
            let v = c.string(what)?;
            if map.insert(k, v).is_some() {
                return Err(ParseError::DuplicateKey { what });
            }
        }
        Ok(map)
    }

    fn rest(&mut self) -> &'a [u8] {
        let out = &self.buf[self.pos..];
        self.pos = self.buf.len();
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chunk(uncompressed: u64, compression: &str, data: &[u8]) -> Vec<u8> {
        let mut b = vec![0u8; 16];
        b.extend(uncompressed.to_le_bytes());
        b.extend(0u32.to_le_bytes());
        b.extend((compression.len() as u32).to_le_bytes());
        b.extend(compression.as_bytes());
        b.extend((data.len() as u64).to_le_bytes());
        b.extend(data);
        b
    }

    #[test]
    fn an_impossible_uncompressed_size_is_refused_before_any_allocation() {
        let lz4_frame = [0x04, 0x22, 0x4d, 0x18, 0x60, 0x40, 0x82, 0, 0, 0, 0];
        let err = chunk_records(&chunk(1 << 40, "lz4", &lz4_frame), u64::MAX)
            .unwrap_err()
            .to_string();
        assert!(err.contains("more than the codec can produce"), "{err}");
        let err = chunk_records(&chunk(1 << 40, "lz4", &lz4_frame), 1 << 20)
            .unwrap_err()
            .to_string();
        assert!(err.contains("over the 1048576 byte limit"), "{err}");
        let err = chunk_records(&chunk(4, "", b"abc"), 1 << 20).unwrap_err().to_string();
        assert!(err.contains("more than the codec"), "{err}");
    }

    #[test]
    fn a_string_longer_than_its_record_is_an_error_not_an_allocation() {
        let mut body = 7u16.to_le_bytes().to_vec();
        body.extend(u32::MAX.to_le_bytes());
        body.extend(b"abc");
        let err = record(op::SCHEMA, &body).unwrap_err().to_string();
        assert!(err.contains("schema name claims 4294967295 bytes, 3 are left"), "{err}");
    }

    /// The ratio bounds must never refuse a real chunk: zeros are as compressible as data gets.
    #[test]
    fn the_most_compressible_chunks_are_within_the_codec_bounds() {
        let zeros = vec![0u8; 8 << 20];
        let mut enc = lz4::EncoderBuilder::new().build(Vec::new()).unwrap();
        std::io::Write::write_all(&mut enc, &zeros).unwrap();
        let (lz4_frame, r) = enc.finish();
        r.unwrap();
        let zstd_frame = zstd::encode_all(&zeros[..], 19).unwrap();
        for (codec, frame) in [("lz4", lz4_frame), ("zstd", zstd_frame)] {
            let out = chunk_records(&chunk(zeros.len() as u64, codec, &frame), 256 << 20);
            assert_eq!(
                out.map(|o| o.len()).map_err(|e| e.to_string()),
                Ok(zeros.len()),
                "{codec}"
            );
        }
    }

    #[test]
    fn a_chunk_that_decompresses_to_a_different_size_is_refused() {
        let data = b"hello world, hello world";
        let mut enc = lz4::EncoderBuilder::new().build(Vec::new()).unwrap();
        std::io::Write::write_all(&mut enc, data).unwrap();
        let (frame, r) = enc.finish();
        r.unwrap();
        assert_eq!(
            chunk_records(&chunk(data.len() as u64, "lz4", &frame), 1 << 20).unwrap(),
            data
        );
        for wrong in [data.len() as u64 - 1, data.len() as u64 + 1] {
            let err = chunk_records(&chunk(wrong, "lz4", &frame), 1 << 20)
                .unwrap_err()
                .to_string();
            assert!(err.contains("the chunk header says"), "{wrong}: {err}");
        }
    }
}
