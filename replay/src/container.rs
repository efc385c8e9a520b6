//! Bounds-checked parsing of the few MCAP records a run log needs, and chunk decoding.
//!
//! Why not the `mcap` crate's readers for damaged files: on a corrupted chunk its streaming
//! decoder can size a buffer from damaged bytes and abort the process on allocation, and a
//! reader must never crash on input. Here every length is checked against the bytes that are
//! really there before anything is allocated, and a chunk is decompressed into a buffer that
//! grows only with real output, capped by the size its header announces.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::io::Read;

/// Opcode byte plus the u64 record length.
pub(crate) const RECORD_PREFIX: usize = 9;

/// Largest uncompressed chunk accepted (a step of a run log is a few MB at most).
const MAX_CHUNK: u64 = 1 << 32;

/// A little-endian cursor that fails instead of reading past its end.
struct Cursor<'a> {
    b: &'a [u8],
    pos: usize,
}

impl<'a> Cursor<'a> {
    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], String> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.b.len()).ok_or_else(|| {
            format!("{what}: needs {n} bytes at offset {} of a {}-byte record", self.pos, self.b.len())
        })?;
        let s = &self.b[self.pos..end];
        self.pos = end;
        Ok(s)
    }
    fn u16(&mut self, what: &str) -> Result<u16, String> {
        Ok(u16::from_le_bytes(self.take(2, what)?.try_into().expect("2 bytes")))
    }
    fn u32(&mut self, what: &str) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.take(4, what)?.try_into().expect("4 bytes")))
    }
    fn u64(&mut self, what: &str) -> Result<u64, String> {
        Ok(u64::from_le_bytes(self.take(8, what)?.try_into().expect("8 bytes")))
    }
    fn string(&mut self, what: &str) -> Result<&'a str, String> {
        let n = self.u32(what)? as usize;
        std::str::from_utf8(self.take(n, what)?).map_err(|_| format!("{what}: not UTF-8"))
    }
    fn rest(&mut self) -> &'a [u8] {
        let s = &self.b[self.pos..];
        self.pos = self.b.len();
        s
    }
}

/// A chunk record's header fields and compressed payload.
pub(crate) struct Chunk<'a> {
    pub uncompressed_size: u64,
    pub uncompressed_crc: u32,
    pub compression: &'a str,
    pub data: &'a [u8],
}

/// The records a run-log reader acts on; everything else is [`Rec::Other`].
pub(crate) enum Rec<'a> {
    Channel { id: u16, topic: &'a str, encoding: &'a str },
    Message { channel: u16, data: &'a [u8] },
    Chunk(Chunk<'a>),
    DataEnd { crc: u32 },
    Footer,
    Other,
}

/// Parses the body of a record with opcode `op`.
pub(crate) fn parse(op: u8, body: &[u8]) -> Result<Rec<'_>, String> {
    use mcap::records::op;
    let mut c = Cursor { b: body, pos: 0 };
    Ok(match op {
        op::CHANNEL => {
            let id = c.u16("channel id")?;
            let _schema = c.u16("channel schema id")?;
            let topic = c.string("channel topic")?;
            let encoding = c.string("channel message encoding")?;
            Rec::Channel { id, topic, encoding }
        }
        op::MESSAGE => {
            let channel = c.u16("message channel id")?;
            let _ = c.take(4 + 8 + 8, "message header")?;
            Rec::Message { channel, data: c.rest() }
        }
        op::CHUNK => {
            let _ = c.take(16, "chunk times")?;
            let uncompressed_size = c.u64("chunk uncompressed size")?;
            let uncompressed_crc = c.u32("chunk CRC")?;
            let compression = c.string("chunk compression")?;
            let n = c.u64("chunk compressed size")?;
            let n = usize::try_from(n).map_err(|_| format!("chunk compressed size {n} too large"))?;
            let data = c.take(n, "chunk data")?;
            Rec::Chunk(Chunk { uncompressed_size, uncompressed_crc, compression, data })
        }
        op::DATA_END => Rec::DataEnd { crc: c.u32("data end CRC")? },
        op::FOOTER => {
            let _ = c.take(8 + 8 + 4, "footer")?;
            Rec::Footer
        }
        _ => Rec::Other,
    })
}

/// The record starting at `pos` of `buf`.
pub(crate) enum Next<'a> {
    /// A whole record; the next one starts at `next`.
    Record { op: u8, body: &'a [u8], next: usize },
    /// `buf` ends exactly at `pos`.
    End,
    /// `buf` ends inside the record (the detail says how).
    Cut(String),
}

pub(crate) fn record_at(buf: &[u8], pos: usize) -> Next<'_> {
    let remaining = buf.len().saturating_sub(pos);
    if remaining == 0 {
        return Next::End;
    }
    if remaining < RECORD_PREFIX {
        return Next::Cut(format!("{remaining} bytes left, less than a record header"));
    }
    let op = buf[pos];
    let len = u64::from_le_bytes(buf[pos + 1..pos + RECORD_PREFIX].try_into().expect("8 bytes"));
    let available = (remaining - RECORD_PREFIX) as u64;
    if len > available {
        return Next::Cut(format!("the record (opcode {op:#04x}) claims {len} bytes but only {available} remain"));
    }
    let next = pos + RECORD_PREFIX + len as usize;
    Next::Record { op, body: &buf[pos + RECORD_PREFIX..next], next }
}

/// The uncompressed records of a chunk, checked against its size and CRC.
pub(crate) fn decompress<'a>(chunk: &Chunk<'a>) -> Result<Cow<'a, [u8]>, String> {
    let size = chunk.uncompressed_size;
    if size > MAX_CHUNK {
        return Err(format!("chunk announces {size} uncompressed bytes, more than a log chunk can hold"));
    }
    let out: Cow<'a, [u8]> = match chunk.compression {
        "" => Cow::Borrowed(chunk.data),
        "zstd" => {
            let mut out = Vec::new();
            let decoder =
                zstd::stream::read::Decoder::with_buffer(chunk.data).map_err(|e| format!("zstd decoder: {e}"))?;
            decoder.take(size + 1).read_to_end(&mut out).map_err(|e| format!("zstd: {e}"))?;
            Cow::Owned(out)
        }
        other => return Err(format!("unsupported chunk compression `{other}`")),
    };
    if out.len() as u64 != size {
        return Err(format!("chunk holds {} bytes, its header says {size}", out.len()));
    }
    if chunk.uncompressed_crc != 0 {
        let crc = crc32fast::hash(&out);
        if crc != chunk.uncompressed_crc {
            return Err(format!("chunk CRC {:08X}, computed {crc:08X}", chunk.uncompressed_crc));
        }
    }
    Ok(out)
}

/// The messages of a chunk as `(channel id, payload)`, in order; channel records met on the way
/// are added to `topics`. Fails on any damage, so a chunk is taken whole or not at all.
pub(crate) fn chunk_messages(
    chunk: &Chunk<'_>,
    topics: &mut BTreeMap<u16, String>,
) -> Result<Vec<(u16, Vec<u8>)>, String> {
    let records = decompress(chunk)?;
    let mut out = Vec::new();
    let mut pos = 0;
    loop {
        match record_at(&records, pos) {
            Next::End => return Ok(out),
            Next::Cut(d) => return Err(format!("inside the chunk at byte {pos}: {d}")),
            Next::Record { op, body, next } => {
                match parse(op, body).map_err(|d| format!("inside the chunk at byte {pos}: {d}"))? {
                    Rec::Channel { id, topic, encoding } => {
                        if encoding != "json" {
                            return Err(format!("channel {topic} has message encoding `{encoding}`, not json"));
                        }
                        topics.insert(id, topic.to_string());
                    }
                    Rec::Message { channel, data } => out.push((channel, data.to_vec())),
                    Rec::Chunk(_) => return Err("a chunk inside a chunk".to_string()),
                    _ => {}
                }
                pos = next;
            }
        }
    }
}
