//! Byte-level readers and writers for the serialisations ROS messages travel in.
//!
//! * ROS 2 CDR: a 4-byte encapsulation header (`[0, id, options, options]`), then the fields,
//!   each primitive aligned to its own size counted from the end of that header. XCDR1
//!   (`id` 0 big-endian, 1 little-endian) aligns 8-byte primitives to 8; XCDR2 plain
//!   (`id` 6/7, `PLAIN_CDR2`) caps alignment at 4. Strings are a `u32` length that counts a
//!   trailing NUL, then the bytes and the NUL.
//! * ROS 1: little-endian, no header, no alignment, strings without NUL.
//!
//! The reader never panics: every read is bounds-checked and reports the byte offset.

use crate::msg::MsgError;

/// How the bytes after the (optional) encapsulation header are laid out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    pub big_endian: bool,
    /// Largest alignment applied (8 for XCDR1, 4 for XCDR2, 1 for ROS 1).
    pub max_align: usize,
    /// Strings carry a trailing NUL counted in their length (CDR) or not (ROS 1).
    pub nul_terminated: bool,
}

impl Layout {
    pub const ROS1: Layout = Layout {
        big_endian: false,
        max_align: 1,
        nul_terminated: false,
    };
}

/// A bounds-checked cursor over one serialised message.
#[derive(Debug)]
pub struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
    /// Alignment is counted from here (the end of the encapsulation header).
    origin: usize,
    layout: Layout,
}

impl<'a> Reader<'a> {
    /// A reader for a ROS 2 CDR message: parses the encapsulation header.
    pub fn cdr(buf: &'a [u8]) -> Result<Self, MsgError> {
        if buf.len() < 4 {
            return Err(MsgError::Truncated {
                offset: 0,
                needed: 4,
                field: "encapsulation header",
            });
        }
        let (big_endian, max_align) = match (buf[0], buf[1]) {
            (0, 0x00) => (true, 8),
            (0, 0x01) => (false, 8),
            (0, 0x06) => (true, 4),
            (0, 0x07) => (false, 4),
            (a, b) => {
                return Err(MsgError::Encapsulation {
                    id: u16::from_be_bytes([a, b]),
                });
            }
        };
        Ok(Reader {
            buf,
            pos: 4,
            origin: 4,
            layout: Layout {
                big_endian,
                max_align,
                nul_terminated: true,
            },
        })
    }

    /// A reader for a ROS 1 message (no header, packed, little-endian).
    pub fn ros1(buf: &'a [u8]) -> Self {
        Reader {
            buf,
            pos: 0,
            origin: 0,
            layout: Layout::ROS1,
        }
    }

    pub fn layout(&self) -> Layout {
        self.layout
    }

    pub fn position(&self) -> usize {
        self.pos
    }

    fn align(&mut self, size: usize) {
        let a = size.min(self.layout.max_align);
        if a > 1 {
            let rel = self.pos - self.origin;
            let pad = (a - rel % a) % a;
            self.pos += pad;
        }
    }

    fn take(&mut self, n: usize, field: &'static str) -> Result<&'a [u8], MsgError> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.buf.len());
        match end {
            Some(end) => {
                let s = &self.buf[self.pos..end];
                self.pos = end;
                Ok(s)
            }
            None => Err(MsgError::Truncated {
                offset: self.pos,
                needed: n,
                field,
            }),
        }
    }

    fn fixed<const N: usize>(&mut self, field: &'static str) -> Result<[u8; N], MsgError> {
        self.align(N);
        let s = self.take(N, field)?;
        let mut b = [0u8; N];
        b.copy_from_slice(s);
        if self.layout.big_endian {
            b.reverse();
        }
        Ok(b)
    }

    pub fn u8(&mut self, field: &'static str) -> Result<u8, MsgError> {
        Ok(self.take(1, field)?[0])
    }
    pub fn bool(&mut self, field: &'static str) -> Result<bool, MsgError> {
        Ok(self.u8(field)? != 0)
    }
    pub fn u32(&mut self, field: &'static str) -> Result<u32, MsgError> {
        self.fixed::<4>(field).map(u32::from_le_bytes)
    }
    pub fn i32(&mut self, field: &'static str) -> Result<i32, MsgError> {
        self.fixed::<4>(field).map(i32::from_le_bytes)
    }
    pub fn f64(&mut self, field: &'static str) -> Result<f64, MsgError> {
        self.fixed::<8>(field).map(f64::from_le_bytes)
    }

    /// A sequence length, checked against the bytes left (each element needs `min_elem` bytes).
    pub fn seq_len(&mut self, min_elem: usize, field: &'static str) -> Result<usize, MsgError> {
        let n = self.u32(field)? as usize;
        let left = self.buf.len() - self.pos;
        if n.saturating_mul(min_elem.max(1)) > left {
            return Err(MsgError::Truncated {
                offset: self.pos,
                needed: n * min_elem.max(1),
                field,
            });
        }
        Ok(n)
    }

    pub fn string(&mut self, field: &'static str) -> Result<String, MsgError> {
        let n = self.seq_len(1, field)?;
        let at = self.pos;
        let mut bytes = self.take(n, field)?;
        if self.layout.nul_terminated {
            // Some writers omit the NUL; an empty string may have length 0.
            if let Some((0, rest)) = bytes.split_last() {
                bytes = rest;
            }
        }
        String::from_utf8(bytes.to_vec()).map_err(|_| MsgError::Utf8 { offset: at, field })
    }

    /// A `uint8[]` sequence, borrowed.
    pub fn bytes(&mut self, field: &'static str) -> Result<&'a [u8], MsgError> {
        let n = self.seq_len(1, field)?;
        self.take(n, field)
    }
}

/// A CDR writer (little-endian XCDR1, the encapsulation ROS 2 publishers use by default).
#[derive(Debug, Default)]
pub struct Writer {
    buf: Vec<u8>,
}

impl Writer {
    pub fn new() -> Self {
        Writer {
            buf: vec![0x00, 0x01, 0x00, 0x00],
        }
    }
    fn align(&mut self, size: usize) {
        while !(self.buf.len() - 4).is_multiple_of(size) {
            self.buf.push(0);
        }
    }
    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }
    pub fn bool(&mut self, v: bool) {
        self.buf.push(u8::from(v));
    }
    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// Writes a sequence length; panics never, saturates lengths beyond `u32` (not reachable
    /// for messages the simulator builds, which are far below 4 GiB).
    pub fn len(&mut self, n: usize) {
        self.u32(u32::try_from(n).unwrap_or(u32::MAX));
    }
    pub fn string(&mut self, s: &str) {
        self.len(s.len() + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }
    pub fn bytes(&mut self, b: &[u8]) {
        self.len(b.len());
        self.buf.extend_from_slice(b);
    }
    pub fn finish(self) -> Vec<u8> {
        self.buf
    }
}
