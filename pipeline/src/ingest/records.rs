//! Reading an MCAP file's records front to back, and replaying what a damaged file still holds.
//!
//! The top level is framed here (magic, then `opcode: u8, length: u64 LE, body`), so a damaged
//! chunk costs that chunk and no more: its length is known, and reading goes on with the next
//! record. Each chunk is unpacked by `mcap`'s sans-IO `LinearReader` fed with that one record:
//! an intact chunk is CRC-checked before any of its records is used; a chunk cut short (a writer
//! that died) gives every complete record before the cut, as `mcap recover` does. A file cut
//! short, a corrupt chunk, a record whose length runs past the end: each is a [`Damage`] with
//! its byte offset, and what was read is still delivered. Memory holds one record (a chunk) at
//! a time; a record that claims more than [`MAX_RECORD_BYTES`] ends the reading, so no length
//! read from the file is ever allocated up front.

use std::collections::BTreeMap;
use std::io::Read;
use std::ops::ControlFlow;

use mcap::records::{Record, op};
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};

use super::decode::Kind;

/// The largest record (a chunk, compressed or not) read.
pub const MAX_RECORD_BYTES: u64 = 256 << 20;

/// A place where the file could not be read as written.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct Damage {
    /// Byte offset of the damaged record (or of the end, for a file cut short).
    pub offset: u64,
    pub why: String,
}

impl std::fmt::Display for Damage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "byte {}: {}", self.offset, self.why)
    }
}

/// How a read ended.
#[derive(Debug, Clone, Default)]
pub struct Outcome {
    /// Messages delivered.
    pub messages: usize,
    /// Where the file was damaged, in file order (empty: read whole, footer included).
    pub damage: Vec<Damage>,
}

pub(super) struct Channel {
    pub topic: String,
    pub schema: String,
    pub encoding: String,
    pub kind: Kind,
}

/// One record of interest from the file.
pub(super) enum Item<'a> {
    Message {
        channel: &'a Channel,
        log_time: u64,
        data: &'a [u8],
    },
    Metadata {
        name: String,
        metadata: BTreeMap<String, String>,
    },
}

/// Why the file cannot be read at all.
#[derive(Debug)]
pub(super) enum Fatal {
    Io(std::io::Error),
    NotMcap(String),
}

struct Counting<R> {
    inner: R,
    offset: u64,
}

impl<R: Read> Counting<R> {
    /// Fills `buf` as far as the file goes; the count read.
    fn fill(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let mut n = 0;
        while n < buf.len() {
            match self.inner.read(&mut buf[n..]) {
                Ok(0) => break,
                Ok(k) => n += k,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(e),
            }
        }
        self.offset += n as u64;
        Ok(n)
    }

    /// Up to `len` bytes, growing the buffer only as bytes arrive.
    fn body(&mut self, len: u64) -> std::io::Result<Vec<u8>> {
        let mut body = Vec::new();
        (&mut self.inner).take(len).read_to_end(&mut body)?;
        self.offset += body.len() as u64;
        Ok(body)
    }
}

/// Why one record could not be used (the file's [`Damage`] says it with the offset).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub(super) enum RecordError {
    #[error("record 0x{opcode:02x}: {what}'s length is cut off")]
    LengthCut { opcode: u8, what: &'static str },
    #[error("record 0x{opcode:02x}: {what} claims {claims} bytes, {left} are left in the record")]
    FieldOverrun {
        opcode: u8,
        what: &'static str,
        claims: usize,
        left: usize,
    },
    #[error("record 0x{opcode:02x}: {what} overruns its length")]
    MapOverrun { opcode: u8, what: &'static str },
    #[error(
        "chunk: record 0x{opcode:02x} of {len} bytes at {at} runs past the chunk's {records_len} bytes of records"
    )]
    PastChunk {
        opcode: u8,
        len: u64,
        at: usize,
        records_len: u64,
    },
    #[error("message on unknown channel {0}")]
    UnknownChannel(u16),
    #[error("cut short")]
    CutShort,
    /// What the `mcap` crate said.
    #[error("{0}")]
    Mcap(String),
}

impl From<mcap::McapError> for RecordError {
    fn from(e: mcap::McapError) -> Self {
        RecordError::Mcap(e.to_string())
    }
}

/// Checks that every length inside a schema, channel or metadata record fits in the record:
/// the `mcap` crate reserves what a string's length claims before reading it, so a corrupt
/// length inside a small record would allocate gigabytes (found by the `mcap_replay` fuzzer).
fn lengths_fit(opcode: u8, body: &[u8]) -> Result<(), RecordError> {
    // A u32-prefixed field at `at`: steps over it, its length checked against what is left.
    let field = |at: &mut usize, what: &'static str| -> Result<usize, RecordError> {
        let n = body
            .get(*at..*at + 4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize)
            .ok_or(RecordError::LengthCut { opcode, what })?;
        *at += 4;
        let left = body.len() - *at;
        if n > left {
            return Err(RecordError::FieldOverrun {
                opcode,
                what,
                claims: n,
                left,
            });
        }
        *at += n;
        Ok(n)
    };
    // A map of strings: its byte length, then keys and values, each a field inside it.
    let strings_map = |at: &mut usize, what: &'static str| -> Result<(), RecordError> {
        let n = field(at, what)?;
        let end = *at;
        let mut i = end - n;
        while i < end {
            field(&mut i, "a metadata key")?;
            field(&mut i, "a metadata value")?;
        }
        if i != end {
            return Err(RecordError::MapOverrun { opcode, what });
        }
        Ok(())
    };
    let mut at = 0usize;
    match opcode {
        op::SCHEMA => {
            at += 2;
            field(&mut at, "the schema name")?;
            field(&mut at, "the schema encoding")?;
            field(&mut at, "the schema data")?;
        }
        op::CHANNEL => {
            at += 4;
            field(&mut at, "the topic")?;
            field(&mut at, "the message encoding")?;
            strings_map(&mut at, "the channel metadata")?;
        }
        op::METADATA => {
            field(&mut at, "the metadata name")?;
            strings_map(&mut at, "the metadata map")?;
        }
        _ => {}
    }
    Ok(())
}

/// In an uncompressed chunk, every record whose header is present must end within the chunk's
/// `records` length: the `mcap` crate's reader subtracts each record's length from what the
/// chunk has left and overflows otherwise (found by the `mcap_replay` fuzzer). A record cut off
/// by the end of the data is left to the reader (it is the damage of a file cut short).
fn uncompressed_records_fit(body: &[u8]) -> Result<(), RecordError> {
    let u64_at = |at: usize| {
        body.get(at..at + 8)
            .map(|b| u64::from_le_bytes(b.try_into().unwrap_or([0; 8])))
    };
    // message_start_time, message_end_time, uncompressed_size (8 each), uncompressed_crc (4),
    // then the compression's name.
    let Some(name_len) = body
        .get(28..32)
        .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize)
    else {
        return Ok(());
    };
    let at = 32usize.saturating_add(name_len);
    if body.get(32..at).is_none_or(|name| !name.is_empty()) {
        return Ok(()); // compressed (checked by the decompressor), or cut before this
    }
    let Some(records_len) = u64_at(at) else {
        return Ok(());
    };
    let start = at + 8;
    let end = (start as u64).saturating_add(records_len);
    let mut r = start;
    while let (Some(&opcode), Some(len)) = (body.get(r), u64_at(r + 1)) {
        let record_end = (r as u64 + 9).saturating_add(len);
        if record_end > end {
            return Err(RecordError::PastChunk {
                opcode,
                len,
                at: r - start,
                records_len,
            });
        }
        if record_end >= end {
            break;
        }
        r = record_end as usize;
    }
    Ok(())
}

struct Records<'f, F> {
    channels: BTreeMap<u16, Channel>,
    schemas: BTreeMap<u16, String>,
    messages: usize,
    f: &'f mut F,
    /// `f` asked to stop.
    stop: bool,
}

impl<F: FnMut(Item<'_>) -> ControlFlow<()>> Records<'_, F> {
    /// Handles one record that is not a chunk.
    fn record(&mut self, opcode: u8, body: &[u8]) -> Result<(), RecordError> {
        if !matches!(
            opcode,
            op::SCHEMA | op::CHANNEL | op::MESSAGE | op::METADATA
        ) {
            return Ok(());
        }
        lengths_fit(opcode, body)?;
        match mcap::parse_record(opcode, body)? {
            Record::Schema { header, .. } => {
                self.schemas.insert(header.id, header.name);
            }
            Record::Channel(c) => {
                let schema = self.schemas.get(&c.schema_id).cloned().unwrap_or_default();
                let kind = Kind::of(&schema, &c.message_encoding);
                self.channels.insert(
                    c.id,
                    Channel {
                        topic: c.topic,
                        schema,
                        encoding: c.message_encoding,
                        kind,
                    },
                );
            }
            Record::Message { header, data } => {
                let channel = self
                    .channels
                    .get(&header.channel_id)
                    .ok_or(RecordError::UnknownChannel(header.channel_id))?;
                self.messages += 1;
                let flow = (self.f)(Item::Message {
                    channel,
                    log_time: header.log_time,
                    data: &data,
                });
                self.stop |= flow.is_break();
            }
            Record::Metadata(m) => {
                let flow = (self.f)(Item::Metadata {
                    name: m.name,
                    metadata: m.metadata,
                });
                self.stop |= flow.is_break();
            }
            _ => {}
        }
        Ok(())
    }

    /// Unpacks one chunk record (`head` and `body` as in the file); a chunk cut short gives its
    /// complete records, an intact one is CRC-checked first.
    fn chunk(&mut self, head: &[u8; 9], body: &[u8], cut: bool) -> Result<(), RecordError> {
        uncompressed_records_fit(body)?;
        let opts = LinearReaderOptions::default()
            .with_skip_start_magic(true)
            .with_skip_end_magic(true)
            .with_record_length_limit(MAX_RECORD_BYTES as usize)
            .with_validate_chunk_crcs(!cut)
            .with_prevalidate_chunk_crcs(!cut);
        let mut reader = LinearReader::new_with_options(opts);
        let mut fed = 0usize;
        let total = head.len() + body.len();
        while let Some(event) = reader.next_event() {
            match event? {
                LinearReadEvent::ReadRequest(need) => {
                    let n = need.min(total - fed);
                    let buf = reader.insert(n);
                    // The record as it stands in the file: the 9 header bytes, then the body.
                    let mut k = 0;
                    while k < n {
                        let at = fed + k;
                        let src = if at < head.len() {
                            &head[at..]
                        } else {
                            &body[at - head.len()..]
                        };
                        let m = src.len().min(n - k);
                        buf[k..k + m].copy_from_slice(&src[..m]);
                        k += m;
                    }
                    fed += n;
                    reader.notify_read(n);
                }
                LinearReadEvent::Record { opcode, data } => self.record(opcode, data)?,
            }
            if self.stop {
                break;
            }
        }
        Ok(())
    }
}

/// Reads the MCAP magic: a file too short for it, or with another, is not an MCAP.
fn read_magic<R: Read>(r: &mut Counting<R>) -> Result<(), Fatal> {
    let mut magic = [0u8; 8];
    let n = r.fill(&mut magic).map_err(Fatal::Io)?;
    if n < magic.len() || magic != *mcap::MAGIC {
        return Err(Fatal::NotMcap(if n < magic.len() {
            format!("only {n} bytes, shorter than the MCAP magic")
        } else {
            "bad magic (not an MCAP file)".into()
        }));
    }
    Ok(())
}

/// A record's header (its bytes, opcode and length), or why the rest cannot be read: the
/// file ends (without its footer, or inside the header), or the length is over
/// `MAX_RECORD_BYTES`.
#[allow(clippy::type_complexity)]
fn read_head<R: Read>(r: &mut Counting<R>) -> Result<Result<([u8; 9], u8, u64), String>, Fatal> {
    let mut head = [0u8; 9];
    let n = r.fill(&mut head).map_err(Fatal::Io)?;
    if n < head.len() {
        return Ok(Err(if n == 0 {
            "the file ends without its footer (cut short)".into()
        } else {
            "the file ends inside a record header (cut short)".into()
        }));
    }
    let opcode = head[0];
    let len = u64::from_le_bytes([
        head[1], head[2], head[3], head[4], head[5], head[6], head[7], head[8],
    ]);
    if len > MAX_RECORD_BYTES {
        return Ok(Err(format!(
            "record (opcode 0x{opcode:02x}) claims {len} bytes, over the {MAX_RECORD_BYTES}-byte limit: the rest is unreadable"
        )));
    }
    Ok(Ok((head, opcode, len)))
}

/// Streams the file's messages and metadata records through `f`, in file order, past any
/// damage that leaves later records readable, until `f` breaks.
pub(super) fn stream<R: Read>(
    r: R,
    mut f: impl FnMut(Item<'_>) -> ControlFlow<()>,
) -> Result<Outcome, Fatal> {
    let mut r = Counting {
        inner: r,
        offset: 0,
    };
    read_magic(&mut r)?;
    let mut rec = Records {
        channels: BTreeMap::new(),
        schemas: BTreeMap::new(),
        messages: 0,
        f: &mut f,
        stop: false,
    };
    let mut damage = Vec::new();
    let mut data_ended = false;
    loop {
        let at = r.offset;
        let (head, opcode, len) = match read_head(&mut r)? {
            Ok(h) => h,
            Err(why) => {
                damage.push(Damage { offset: at, why });
                break;
            }
        };
        let body = r.body(len).map_err(Fatal::Io)?;
        let cut = (body.len() as u64) < len;
        let res = match opcode {
            op::FOOTER if !cut => break,
            op::DATA_END => {
                data_ended = true;
                Ok(())
            }
            op::CHUNK => rec.chunk(&head, &body, cut),
            // The summary repeats schemas and channels; nothing new lives there.
            _ if data_ended => Ok(()),
            _ if cut => Err(RecordError::CutShort),
            _ => rec.record(opcode, &body),
        };
        if cut {
            // A chunk cut short ends in an error of its own; what matters is the cut.
            let what = if opcode == op::CHUNK {
                "the file ends inside a chunk (cut short); its complete records were read"
            } else {
                "the file ends inside a record (cut short)"
            };
            damage.push(Damage {
                offset: at,
                why: what.into(),
            });
            break;
        }
        if rec.stop {
            break;
        }
        if let Err(why) = res {
            let what = if opcode == op::CHUNK {
                "corrupt chunk, skipped"
            } else {
                "corrupt record, skipped"
            };
            damage.push(Damage {
                offset: at,
                why: format!("{what}: {why}"),
            });
        }
    }
    Ok(Outcome {
        messages: rec.messages,
        damage,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn string(b: &mut Vec<u8>, s: &str) {
        b.extend_from_slice(&(s.len() as u32).to_le_bytes());
        b.extend_from_slice(s.as_bytes());
    }

    #[test]
    fn lengths_inside_a_record_must_fit_it() {
        // A channel: id, schema id, topic, encoding, a metadata map of one pair.
        let mut c = vec![1, 0, 1, 0];
        string(&mut c, "/points");
        string(&mut c, "cdr");
        let mut m = Vec::new();
        string(&mut m, "k");
        string(&mut m, "v");
        c.extend_from_slice(&(m.len() as u32).to_le_bytes());
        c.extend_from_slice(&m);
        assert_eq!(lengths_fit(op::CHANNEL, &c), Ok(()));
        assert!(mcap::parse_record(op::CHANNEL, &c).is_ok());
        // The metadata value claiming 3 GB (the fuzzer's out-of-memory input had such a one).
        let at = c.len() - 5;
        let mut bad = c.clone();
        bad[at..at + 4].copy_from_slice(&3_000_000_000u32.to_le_bytes());
        let e = lengths_fit(op::CHANNEL, &bad).unwrap_err();
        assert!(e.to_string().contains("claims 3000000000 bytes"), "{e}");
        // The topic's length, the map's length, and a record cut inside a length.
        for at in [4, c.len() - 4 - m.len()] {
            let mut bad = c.clone();
            bad[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
            assert!(lengths_fit(op::CHANNEL, &bad).is_err());
        }
        assert!(lengths_fit(op::CHANNEL, &c[..6]).is_err());
        let mut s = vec![1, 0];
        string(&mut s, "sensor_msgs/msg/PointCloud2");
        string(&mut s, "ros2msg");
        s.extend_from_slice(&u32::MAX.to_le_bytes());
        assert!(lengths_fit(op::SCHEMA, &s).is_err());
    }
}
