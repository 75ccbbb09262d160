//! One LZ4 frame decompressed straight into a growing output, through liblz4's frame API.
//!
//! Why not `lz4::Decoder`: it always verifies the frame's content checksum (XXH32 over every
//! decompressed byte), which was about a fifth of ingest's time on camera logs. MCAP already keeps
//! a CRC-32 of each chunk's decompressed bytes, and ingest checks it, so where the chunk has one
//! the frame's checksum is skipped (liblz4's `skipChecksums`); where it has none, the frame's
//! checksum is the only check left and is kept.
//!
//! The output grows only with the bytes liblz4 actually produces, up to one byte past the size
//! the chunk declares, so a lying size field costs no memory and a stream longer than declared is
//! caught without decoding all of it.

use std::ffi::CStr;

use lz4_sys::{
    LZ4F_VERSION, LZ4F_createDecompressionContext, LZ4F_decompress, LZ4F_freeDecompressionContext, LZ4F_getErrorName,
    LZ4F_isError, LZ4FDecompressOptions, LZ4FDecompressionContext, size_t,
};

/// Whether the frame's own content checksum is verified.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameChecksum {
    Verify,
    /// Another check covers the same bytes.
    Skip,
}

/// Why a frame does not decompress.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    #[error("liblz4: {0}")]
    Codec(String),
    #[error("the lz4 frame ends before its end mark (truncated)")]
    Truncated,
    #[error("the lz4 frame holds more than {limit} bytes")]
    Longer { limit: u64 },
}

/// Decompresses the frame at the start of `data` into at most `limit` bytes, reserving `first`
/// bytes up front (bounded by `limit`). Bytes after the frame's end mark are ignored, as
/// `lz4::Decoder` does.
pub fn decompress(data: &[u8], limit: u64, first: u64, checksum: FrameChecksum) -> Result<Vec<u8>, FrameError> {
    let context = Context::new()?;
    let options = LZ4FDecompressOptions {
        stable_dst: 0,
        // liblz4 1.10's layout: { stableDst, skipChecksums, reserved1, reserved0 }.
        reserved: [u32::from(checksum == FrameChecksum::Skip), 0, 0],
    };
    let mut out: Vec<u8> = Vec::with_capacity(first.min(limit) as usize);
    let mut src = data;
    loop {
        let room = limit.saturating_sub(out.len() as u64);
        if room > 0 && out.len() == out.capacity() {
            // Doubling, never past the limit.
            out.reserve(room.min(out.capacity().max(1 << 16) as u64) as usize);
        }
        let spare = out.spare_capacity_mut();
        let mut produced: size_t = spare.len().min(room as usize);
        let mut consumed: size_t = src.len();
        // SAFETY: `spare` is writable for `produced` bytes and `src` readable for `consumed`;
        // liblz4 writes at most `produced` bytes and reports in both how many it used.
        let next = unsafe {
            LZ4F_decompress(
                context.0,
                spare.as_mut_ptr().cast::<u8>(),
                &mut produced,
                src.as_ptr(),
                &mut consumed,
                &options,
            )
        };
        check(next)?;
        // SAFETY: liblz4 initialised the first `produced` bytes of the spare capacity.
        unsafe { out.set_len(out.len() + produced) };
        src = &src[consumed..];
        if next == 0 {
            return Ok(out);
        }
        // With no room left, liblz4 can still read the end mark; stuck, it wants to write.
        if room == 0 && consumed == 0 {
            return Err(FrameError::Longer { limit });
        }
        if src.is_empty() {
            return Err(FrameError::Truncated);
        }
        if produced == 0 && consumed == 0 {
            return Err(FrameError::Codec("no progress on a non-empty input".into()));
        }
    }
}

fn check(code: size_t) -> Result<(), FrameError> {
    // SAFETY: both take any code and return a flag or a static string.
    unsafe {
        if LZ4F_isError(code) == 0 {
            return Ok(());
        }
        let name = CStr::from_ptr(LZ4F_getErrorName(code));
        Err(FrameError::Codec(name.to_string_lossy().into_owned()))
    }
}

struct Context(LZ4FDecompressionContext);

impl Context {
    fn new() -> Result<Self, FrameError> {
        let mut context = LZ4FDecompressionContext(std::ptr::null_mut());
        // SAFETY: liblz4 fills `context` or returns an error code.
        check(unsafe { LZ4F_createDecompressionContext(&mut context, LZ4F_VERSION) })?;
        Ok(Self(context))
    }
}

impl Drop for Context {
    fn drop(&mut self) {
        // SAFETY: created by `LZ4F_createDecompressionContext` and freed once.
        unsafe {
            LZ4F_freeDecompressionContext(LZ4FDecompressionContext(self.0.0));
        }
    }
}

#[cfg(test)]
mod tests {
    use std::io::Write;

    use super::*;

    fn frame(bytes: &[u8], checksum: bool) -> Vec<u8> {
        let mut encoder = lz4::EncoderBuilder::new()
            .checksum(if checksum {
                lz4::ContentChecksum::ChecksumEnabled
            } else {
                lz4::ContentChecksum::NoChecksum
            })
            .build(Vec::new())
            .unwrap();
        encoder.write_all(bytes).unwrap();
        let (out, result) = encoder.finish();
        result.unwrap();
        out
    }

    fn sample(n: usize) -> Vec<u8> {
        // Compressible like a camera image, with some noise so matches vary.
        (0..n)
            .map(|i| ((i / 7) % 13) as u8 ^ ((i * 2_654_435_761) >> 29) as u8)
            .collect()
    }

    #[test]
    fn gives_what_lz4_decoder_gives_whatever_the_first_reservation() {
        let bytes = sample(3 << 20);
        let compressed = frame(&bytes, true);
        for first in [0, 1, 1000, 3 << 20, 64 << 20] {
            for checksum in [FrameChecksum::Verify, FrameChecksum::Skip] {
                let got = decompress(&compressed, bytes.len() as u64 + 1, first, checksum).unwrap();
                assert!(got == bytes, "first {first}, {checksum:?}");
            }
        }
    }

    #[test]
    fn a_bad_content_checksum_fails_only_when_verified() {
        let bytes = sample(200_000);
        let mut compressed = frame(&bytes, true);
        let last = compressed.len() - 1;
        compressed[last] ^= 0x40;
        let err = decompress(&compressed, 1 << 20, 1 << 20, FrameChecksum::Verify).unwrap_err();
        assert!(matches!(err, FrameError::Codec(ref m) if m.contains("ecksum")), "{err}");
        let got = decompress(&compressed, 1 << 20, 1 << 20, FrameChecksum::Skip).unwrap();
        assert!(got == bytes);
    }

    #[test]
    fn a_frame_without_checksum_reads_either_way() {
        let bytes = sample(100_000);
        let compressed = frame(&bytes, false);
        for checksum in [FrameChecksum::Verify, FrameChecksum::Skip] {
            assert!(decompress(&compressed, 1 << 20, 0, checksum).unwrap() == bytes);
        }
    }

    #[test]
    fn longer_than_the_limit_is_caught() {
        let bytes = sample(500_000);
        let compressed = frame(&bytes, true);
        let err = decompress(&compressed, 499_999, 1000, FrameChecksum::Skip).unwrap_err();
        assert_eq!(err, FrameError::Longer { limit: 499_999 });
        assert!(decompress(&compressed, 500_000, 1000, FrameChecksum::Skip).unwrap() == bytes);
    }

    #[test]
    fn truncated_and_garbled_frames_are_errors() {
        let bytes = sample(300_000);
        let compressed = frame(&bytes, true);
        for cut in [0, 3, 7, compressed.len() / 2, compressed.len() - 1] {
            let err = decompress(&compressed[..cut], 1 << 20, 1 << 20, FrameChecksum::Skip);
            assert!(err.is_err(), "cut at {cut} read back");
        }
        let mut garbled = compressed.clone();
        garbled[0] ^= 0xff;
        assert!(matches!(
            decompress(&garbled, 1 << 20, 0, FrameChecksum::Skip),
            Err(FrameError::Codec(_))
        ));
    }
}
