//! Little-endian CDR (XCDR1), as rosbag2 stores ROS 2 messages: a 4-byte encapsulation header,
//! then each primitive aligned to its size counted from the byte after that header. The reader
//! checks every length against the bytes left before it slices or allocates anything.

/// Encapsulation header of little-endian plain CDR.
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Why a message does not decode.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CdrError {
    #[error("message of {0} bytes is shorter than the 4-byte CDR encapsulation header")]
    NoHeader(usize),
    #[error("CDR encapsulation {0:#04x}{1:02x} is not little-endian plain CDR (0x0001)")]
    Encapsulation(u8, u8),
    #[error("{what} at byte {at} needs {need} bytes, {left} are left: the message is cut short or not this type")]
    Short {
        what: &'static str,
        at: usize,
        need: u64,
        left: usize,
    },
    #[error("{what} is not UTF-8")]
    NotUtf8 { what: &'static str },
}

/// Reads one CDR message, borrowing from its bytes.
pub struct CdrReader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> CdrReader<'a> {
    pub fn new(buf: &'a [u8]) -> Result<Self, CdrError> {
        if buf.len() < 4 {
            return Err(CdrError::NoHeader(buf.len()));
        }
        if buf[0] != 0x00 || buf[1] != 0x01 {
            return Err(CdrError::Encapsulation(buf[0], buf[1]));
        }
        Ok(Self { buf, pos: 4 })
    }

    fn align(&mut self, n: usize) {
        let rel = self.pos - 4;
        self.pos += (n - rel % n) % n;
    }

    fn take(&mut self, n: u64, what: &'static str) -> Result<&'a [u8], CdrError> {
        let left = self.buf.len().saturating_sub(self.pos);
        match usize::try_from(n).ok().filter(|&n| n <= left) {
            Some(n) => {
                let s = &self.buf[self.pos..self.pos + n];
                self.pos += n;
                Ok(s)
            }
            None => Err(CdrError::Short {
                what,
                at: self.pos,
                need: n,
                left,
            }),
        }
    }

    pub fn u8(&mut self, what: &'static str) -> Result<u8, CdrError> {
        Ok(self.take(1, what)?[0])
    }

    pub fn u32(&mut self, what: &'static str) -> Result<u32, CdrError> {
        self.align(4);
        let b = self.take(4, what)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    pub fn i32(&mut self, what: &'static str) -> Result<i32, CdrError> {
        Ok(self.u32(what)? as i32)
    }

    pub fn f64(&mut self, what: &'static str) -> Result<f64, CdrError> {
        self.align(8);
        let b = self.take(8, what)?;
        Ok(f64::from_le_bytes(b.try_into().unwrap_or_default()))
    }

    /// A string: its length (with the closing NUL), its bytes, the NUL.
    pub fn string(&mut self, what: &'static str) -> Result<&'a str, CdrError> {
        let n = self.u32(what)?;
        let bytes = self.take(u64::from(n), what)?;
        let text = bytes.strip_suffix(&[0]).unwrap_or(bytes);
        std::str::from_utf8(text).map_err(|_| CdrError::NotUtf8 { what })
    }

    /// A `uint8[]`: its length, then its bytes.
    pub fn bytes(&mut self, what: &'static str) -> Result<&'a [u8], CdrError> {
        let n = self.u32(what)?;
        self.take(u64::from(n), what)
    }

    /// A `float64[]`: its count, then the values.
    pub fn f64_seq(&mut self, what: &'static str) -> Result<Vec<f64>, CdrError> {
        let n = self.u32(what)?;
        self.align(8);
        let bytes = self.take(u64::from(n) * 8, what)?;
        Ok(bytes
            .chunks_exact(8)
            .map(|b| f64::from_le_bytes(b.try_into().unwrap_or_default()))
            .collect())
    }

    /// A `float64[N]`.
    pub fn f64_array<const N: usize>(&mut self, what: &'static str) -> Result<[f64; N], CdrError> {
        let mut out = [0.0; N];
        for v in &mut out {
            *v = self.f64(what)?;
        }
        Ok(out)
    }
}

/// Writes one CDR message the way a ROS 2 middleware serialises it.
pub struct CdrWriter {
    buf: Vec<u8>,
}

impl CdrWriter {
    pub fn with_capacity(n: usize) -> Self {
        let mut buf = Vec::with_capacity(n + 4);
        buf.extend_from_slice(&CDR_LE_HEADER);
        Self { buf }
    }

    fn align(&mut self, n: usize) {
        while !(self.buf.len() - 4).is_multiple_of(n) {
            self.buf.push(0);
        }
    }

    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }

    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    pub fn i32(&mut self, v: i32) {
        self.u32(v as u32);
    }

    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    pub fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }

    pub fn bytes(&mut self, b: &[u8]) {
        self.u32(b.len() as u32);
        self.buf.extend_from_slice(b);
    }

    pub fn f64_seq(&mut self, values: &[f64]) {
        self.u32(values.len() as u32);
        for v in values {
            self.f64(*v);
        }
    }

    pub fn finish(self) -> Vec<u8> {
        self.buf
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_back_what_it_writes_with_alignment() {
        let mut w = CdrWriter::with_capacity(64);
        w.u8(7);
        w.string("ab");
        w.f64(1.5);
        w.f64_seq(&[2.0, -3.0]);
        w.bytes(&[1, 2, 3]);
        let buf = w.finish();
        // The u8 right after the header; the string's length then waits for a 4-byte boundary.
        assert_eq!(&buf[..5], &[0, 1, 0, 0, 7]);
        let mut r = CdrReader::new(&buf).unwrap();
        assert_eq!(r.u8("a").unwrap(), 7);
        assert_eq!(r.string("b").unwrap(), "ab");
        assert_eq!(r.f64("c").unwrap(), 1.5);
        assert_eq!(r.f64_seq("d").unwrap(), vec![2.0, -3.0]);
        assert_eq!(r.bytes("e").unwrap(), &[1, 2, 3]);
    }

    #[test]
    fn a_length_past_the_end_is_an_error_not_an_allocation() {
        let mut buf = CDR_LE_HEADER.to_vec();
        buf.extend_from_slice(&u32::MAX.to_le_bytes());
        let err = CdrReader::new(&buf).unwrap().bytes("image data").unwrap_err();
        assert!(matches!(err, CdrError::Short { what: "image data", .. }), "{err}");
        let mut seq = CDR_LE_HEADER.to_vec();
        seq.extend_from_slice(&(u32::MAX / 2).to_le_bytes());
        assert!(CdrReader::new(&seq).unwrap().f64_seq("d").is_err());
        assert_eq!(CdrReader::new(&[0, 0, 0, 0]).err(), Some(CdrError::Encapsulation(0, 0)));
    }
}
