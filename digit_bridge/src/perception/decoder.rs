//! The byte stream of a perception stream's TCP port, decoded without I/O: fed bytes in any
//! chunking (one at a time included), it finds each `["perception-stream-frame", {...}]`
//! header, reads exactly the data it announces, and hands out whole frames.
//!
//! What goes wrong is counted and named, never fatal: bytes before a header are skipped; a
//! header that runs past [`Limits::max_header_bytes`] or does not parse is dropped; a frame
//! that announces more than [`Limits::max_data_bytes`] is refused before anything is
//! allocated for it; a torn frame (the next header arrives before the announced data is
//! complete) is dropped and the decoder resynchronises on that header.

use memchr::memmem;

use super::header::{FrameHeader, HeaderError};

/// Where every header starts.
pub const MARKER: &[u8] = b"[\"perception-stream-frame\"";

/// The bounds a frame must keep.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// A header longer than this is dropped (a real one is well under 2 KiB).
    pub max_header_bytes: usize,
    /// A frame announcing more data than this is refused (a 400k-point XYZIRT frame is 9.6 MB).
    pub max_data_bytes: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_header_bytes: 64 * 1024,
            max_data_bytes: 64 * 1024 * 1024,
        }
    }
}

/// What the decoder saw, for the report.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct Counts {
    pub frames: u64,
    /// Frames cut short by the next header.
    pub torn: u64,
    /// Frames announcing more than the limit.
    pub oversize: u64,
    /// Headers that did not parse or ran too long.
    pub bad_headers: u64,
    /// Bytes that were part of no frame.
    pub skipped_bytes: u64,
}

/// One frame: its header and exactly the data it announced.
#[derive(Debug, Clone, PartialEq)]
pub struct RawFrame {
    pub header: FrameHeader,
    pub data: Vec<u8>,
}

/// A frame the decoder dropped, and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DecodeError {
    #[error(
        "a torn frame: {got} of the {announced} data bytes announced came before the next header"
    )]
    Torn { announced: usize, got: usize },
    #[error("a frame announcing {announced} data bytes, over the limit of {max}")]
    Oversize { announced: usize, max: usize },
    #[error("a header over {max} bytes long")]
    HeaderTooLong { max: usize },
    #[error("a bad header: {0}")]
    BadHeader(HeaderError),
}

#[derive(Debug)]
enum State {
    /// Looking for [`MARKER`].
    Seek,
    /// In a header that starts at `pos`: the bracket scan so far.
    Header(Scan),
    /// Reading `len` data bytes that start at `pos`; `searched` bytes of them were checked
    /// for a next header.
    Data {
        header: Box<FrameHeader>,
        len: usize,
        searched: usize,
    },
}

/// Bracket matching over JSON text, aware of strings and escapes.
#[derive(Debug, Default)]
struct Scan {
    at: usize,
    depth: usize,
    in_string: bool,
    escaped: bool,
}

/// The sans-IO decoder.
#[derive(Debug)]
pub struct FrameDecoder {
    buf: Vec<u8>,
    /// Where the unconsumed bytes of `buf` start.
    pos: usize,
    state: State,
    limits: Limits,
    counts: Counts,
    finder: memmem::Finder<'static>,
}

impl Default for FrameDecoder {
    fn default() -> Self {
        FrameDecoder::new(Limits::default())
    }
}

impl FrameDecoder {
    pub fn new(limits: Limits) -> Self {
        FrameDecoder {
            buf: Vec::new(),
            pos: 0,
            state: State::Seek,
            limits,
            counts: Counts::default(),
            finder: memmem::Finder::new(MARKER),
        }
    }

    pub fn counts(&self) -> &Counts {
        &self.counts
    }

    /// Bytes held, not yet handed out.
    pub fn buffered(&self) -> usize {
        self.buf.len() - self.pos
    }

    /// Adds bytes from the connection.
    pub fn push(&mut self, bytes: &[u8]) {
        // Drop what was consumed before growing (keeps the buffer at about one frame).
        if self.pos > 0 && self.pos >= self.buf.len() / 2 {
            // Offsets in the state are relative to `pos`: nothing else moves.
            self.buf.drain(..self.pos);
            self.pos = 0;
        }
        self.buf.extend_from_slice(bytes);
    }

    /// The next frame, or the next frame dropped (with why); `None` until more bytes come.
    pub fn next_frame(&mut self) -> Option<Result<RawFrame, DecodeError>> {
        loop {
            match &mut self.state {
                State::Seek => {
                    let hay = &self.buf[self.pos..];
                    match self.finder.find(hay) {
                        Some(i) => {
                            self.skip(i);
                            self.state = State::Header(Scan::default());
                        }
                        None => {
                            // Keep a tail that may be the start of a marker.
                            let keep = (MARKER.len() - 1).min(hay.len());
                            self.skip(hay.len() - keep);
                            return None;
                        }
                    }
                }
                State::Header(scan) => {
                    let text = &self.buf[self.pos..];
                    let end = scan_brackets(scan, text);
                    let max = self.limits.max_header_bytes;
                    match end {
                        None if text.len() > max => {
                            return Some(Err(self.bad_header(DecodeError::HeaderTooLong { max })));
                        }
                        None => return None,
                        Some(n) if n > max => {
                            return Some(Err(self.bad_header(DecodeError::HeaderTooLong { max })));
                        }
                        Some(n) => match FrameHeader::parse(&text[..n]) {
                            Err(e) => {
                                return Some(Err(self.bad_header(DecodeError::BadHeader(e))));
                            }
                            Ok(header) => {
                                let len = header.data_len().unwrap_or(usize::MAX);
                                self.pos += n;
                                if len > self.limits.max_data_bytes {
                                    self.counts.oversize += 1;
                                    // Its data is skipped as bytes of no frame, up to the next
                                    // header.
                                    self.state = State::Seek;
                                    return Some(Err(DecodeError::Oversize {
                                        announced: len,
                                        max: self.limits.max_data_bytes,
                                    }));
                                }
                                self.state = State::Data {
                                    header: Box::new(header),
                                    len,
                                    searched: 0,
                                };
                            }
                        },
                    }
                }
                State::Data { len, searched, .. } => {
                    let (len, have) = (*len, self.buf.len() - self.pos);
                    // A next header inside the announced data means this frame was torn. The
                    // search overlaps the last bytes already searched, so a marker split
                    // across pushes is found.
                    let upto = have.min(len);
                    let from = searched.saturating_sub(MARKER.len() - 1);
                    if let Some(i) = self
                        .finder
                        .find(&self.buf[self.pos + from..self.pos + upto])
                    {
                        let got = from + i;
                        self.counts.torn += 1;
                        self.counts.skipped_bytes += got as u64;
                        self.pos += got;
                        self.state = State::Header(Scan::default());
                        return Some(Err(DecodeError::Torn {
                            announced: len,
                            got,
                        }));
                    }
                    *searched = upto;
                    if have < len {
                        return None;
                    }
                    let data = self.buf[self.pos..self.pos + len].to_vec();
                    self.pos += len;
                    self.counts.frames += 1;
                    if let State::Data { header, .. } =
                        std::mem::replace(&mut self.state, State::Seek)
                    {
                        return Some(Ok(RawFrame {
                            header: *header,
                            data,
                        }));
                    }
                }
            }
        }
    }

    /// Skips `n` bytes of no frame.
    fn skip(&mut self, n: usize) {
        self.pos += n;
        self.counts.skipped_bytes += n as u64;
    }

    /// Drops a header: its first byte is skipped and the search goes on after it.
    fn bad_header(&mut self, e: DecodeError) -> DecodeError {
        self.counts.bad_headers += 1;
        self.skip(1);
        self.state = State::Seek;
        e
    }
}

/// Scans `text` (from a header's first `[`) on from `scan.at`; the header's length once its
/// brackets close.
fn scan_brackets(scan: &mut Scan, text: &[u8]) -> Option<usize> {
    while scan.at < text.len() {
        let c = text[scan.at];
        scan.at += 1;
        if scan.in_string {
            if scan.escaped {
                scan.escaped = false;
            } else if c == b'\\' {
                scan.escaped = true;
            } else if c == b'"' {
                scan.in_string = false;
            }
            continue;
        }
        match c {
            b'"' => scan.in_string = true,
            b'[' | b'{' => scan.depth += 1,
            b']' | b'}' => {
                scan.depth = scan.depth.saturating_sub(1);
                if scan.depth == 0 {
                    return Some(scan.at);
                }
            }
            _ => {}
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::perception::header::matrix_json;
    use nalgebra::Matrix4;

    /// A frame as the robot writes it: the header, then `size` XYZ points.
    fn frame(size: usize, fill: f32, extra: &str) -> Vec<u8> {
        let id = matrix_json(&Matrix4::identity());
        let mut out = format!(
            r#"["perception-stream-frame", {{"format": "XYZ", "size": {size}, "T-base-to-stream": {id}, "T-world-to-base": {id}, "note": "[brackets] in a \"string\"{extra}"}}]"#
        )
        .into_bytes();
        for k in 0..size * 3 {
            out.extend_from_slice(&(fill + k as f32).to_le_bytes());
        }
        out
    }

    fn decode_chunked(bytes: &[u8], chunk: usize) -> (Vec<Result<RawFrame, DecodeError>>, Counts) {
        let mut d = FrameDecoder::default();
        let mut out = vec![];
        for c in bytes.chunks(chunk) {
            d.push(c);
            while let Some(f) = d.next_frame() {
                out.push(f);
            }
        }
        (out, d.counts().clone())
    }

    #[test]
    fn frames_come_out_whole_in_any_chunking() {
        let mut bytes = b"garbage before".to_vec();
        for (k, size) in [3usize, 0, 40, 1].into_iter().enumerate() {
            bytes.extend(frame(size, k as f32 * 100.0, ""));
        }
        for chunk in [1, 2, 3, 7, 26, 27, 64, 1000, bytes.len()] {
            let (frames, counts) = decode_chunked(&bytes, chunk);
            assert_eq!(frames.len(), 4, "chunk {chunk}");
            for (f, (k, size)) in frames
                .iter()
                .zip([3usize, 0, 40, 1].into_iter().enumerate())
            {
                let f = f.as_ref().unwrap();
                assert_eq!(f.data.len(), size * 12);
                if size > 0 {
                    let first = f32::from_le_bytes(f.data[..4].try_into().unwrap());
                    assert_eq!(first, k as f32 * 100.0);
                }
                assert_eq!(f.header.fields["note"], "[brackets] in a \"string\"");
            }
            assert_eq!(counts.frames, 4);
            assert_eq!(counts.skipped_bytes, 14, "chunk {chunk}");
        }
    }

    #[test]
    fn a_torn_frame_is_counted_once_and_the_next_is_read() {
        let whole = frame(50, 1.0, "");
        let mut bytes = whole[..whole.len() - 100].to_vec();
        bytes.extend(frame(5, 2.0, ""));
        for chunk in [1, 5, 33, bytes.len()] {
            let (frames, counts) = decode_chunked(&bytes, chunk);
            assert_eq!(frames.len(), 2, "chunk {chunk}");
            assert!(
                matches!(
                    frames[0],
                    Err(DecodeError::Torn {
                        announced: 600,
                        got: 500
                    })
                ),
                "{:?}",
                frames[0]
            );
            assert_eq!(frames[1].as_ref().unwrap().data.len(), 60);
            assert_eq!((counts.torn, counts.frames), (1, 1));
        }
    }

    #[test]
    fn an_oversize_frame_is_refused_without_allocating_and_the_next_is_read() {
        let id = matrix_json(&Matrix4::identity());
        let mut bytes = format!(
            r#"["perception-stream-frame", {{"format": "XYZIRT", "size": 1000000000000, "T-base-to-stream": {id}, "T-world-to-base": {id}}}]"#
        )
        .into_bytes();
        bytes.extend_from_slice(&[7u8; 300]);
        bytes.extend(frame(2, 0.0, ""));
        let (frames, counts) = decode_chunked(&bytes, 64);
        assert!(
            matches!(frames[0], Err(DecodeError::Oversize { .. })),
            "{:?}",
            frames[0]
        );
        assert_eq!(frames[1].as_ref().unwrap().data.len(), 24);
        assert_eq!((counts.oversize, counts.frames), (1, 1));
    }

    #[test]
    fn bad_and_endless_headers_are_dropped() {
        let mut bytes = br#"["perception-stream-frame", {"format": "PLY", "size": 1}]"#.to_vec();
        bytes.extend(frame(1, 0.0, ""));
        // A header that never closes, longer than the limit.
        bytes.extend_from_slice(MARKER);
        bytes.extend_from_slice(&[b'['; 1200]);
        bytes.extend(frame(1, 5.0, ""));
        let mut d = FrameDecoder::new(Limits {
            max_header_bytes: 1000,
            ..Limits::default()
        });
        let mut out = vec![];
        for c in bytes.chunks(9) {
            d.push(c);
            while let Some(f) = d.next_frame() {
                out.push(f);
            }
        }
        let kinds: Vec<&str> = out
            .iter()
            .map(|f| match f {
                Ok(_) => "frame",
                Err(DecodeError::BadHeader(_)) => "bad",
                Err(DecodeError::HeaderTooLong { .. }) => "long",
                Err(e) => panic!("{e}"),
            })
            .collect();
        assert_eq!(kinds, ["bad", "frame", "long", "frame"]);
        assert_eq!(d.counts().bad_headers, 2);
    }

    #[test]
    fn garbage_alone_is_skipped_in_bounded_memory() {
        let mut d = FrameDecoder::default();
        let junk = vec![0x5bu8; 4096];
        for _ in 0..1000 {
            d.push(&junk);
            assert!(d.next_frame().is_none());
        }
        assert!(d.buffered() < MARKER.len() + 4096, "{}", d.buffered());
        assert_eq!(d.counts().frames, 0);
    }
}
