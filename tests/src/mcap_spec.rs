//! An MCAP reader written from the specification (<https://mcap.dev/spec>), independent of the
//! `mcap` crate the stack writes with: what a tool that reads a file record by record, as
//! Foxglove's readers do without the summary, finds in a recording (complete or cut off).

use std::collections::HashSet;

const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";
const OP_FOOTER: u8 = 0x02;
const OP_SCHEMA: u8 = 0x03;
const OP_CHANNEL: u8 = 0x04;
const OP_MESSAGE: u8 = 0x05;
const OP_CHUNK: u8 = 0x06;

/// What a record-by-record read of a file found.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct SpecRead {
    /// Message records, in chunks and outside them.
    pub messages: usize,
    /// Messages per channel topic, in file order of the channels.
    pub topics: Vec<(String, usize)>,
    /// Whole chunks read.
    pub chunks: usize,
    /// The file ends with its footer and closing magic.
    pub closed: bool,
    /// Where the file ends inside a record (a cut-off write), if it does.
    pub cut_at: Option<u64>,
    /// The first thing against the specification: a length beyond the file (the placeholder
    /// `!0` of a chunk being written), a bad CRC, a message on a channel not defined before it.
    pub error: Option<String>,
}

struct Cursor<'a> {
    data: &'a [u8],
    pos: usize,
}

impl<'a> Cursor<'a> {
    fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        let end = self.pos.checked_add(n)?;
        let s = self.data.get(self.pos..end)?;
        self.pos = end;
        Some(s)
    }
    fn u16(&mut self) -> Option<u16> {
        Some(u16::from_le_bytes(self.take(2)?.try_into().ok()?))
    }
    fn u32(&mut self) -> Option<u32> {
        Some(u32::from_le_bytes(self.take(4)?.try_into().ok()?))
    }
    fn u64(&mut self) -> Option<u64> {
        Some(u64::from_le_bytes(self.take(8)?.try_into().ok()?))
    }
    fn string(&mut self) -> Option<String> {
        let n = self.u32()? as usize;
        Some(String::from_utf8_lossy(self.take(n)?).into_owned())
    }
}

/// The channels known so far and what reading found, carried through the records.
#[derive(Default)]
struct State {
    schemas: HashSet<u16>,
    channels: Vec<(u16, String, usize)>,
    read: SpecRead,
}

impl State {
    /// One record (opcode, content); `false` when it breaks the specification.
    fn record(&mut self, op: u8, body: &[u8]) -> bool {
        let mut c = Cursor { data: body, pos: 0 };
        match op {
            OP_SCHEMA => match c.u16() {
                Some(id) => {
                    self.schemas.insert(id);
                }
                None => return self.fail("a schema record too short"),
            },
            OP_CHANNEL => {
                let (Some(id), Some(schema), Some(topic)) = (c.u16(), c.u16(), c.string()) else {
                    return self.fail("a channel record too short");
                };
                if schema != 0 && !self.schemas.contains(&schema) {
                    return self.fail(&format!("channel {topic} on schema {schema} not defined"));
                }
                if !self.channels.iter().any(|ch| ch.0 == id) {
                    self.channels.push((id, topic, 0));
                }
            }
            OP_MESSAGE => {
                let Some(id) = c.u16() else {
                    return self.fail("a message record too short");
                };
                let Some(ch) = self.channels.iter_mut().find(|ch| ch.0 == id) else {
                    return self.fail(&format!("a message on channel {id}, not defined before it"));
                };
                ch.2 += 1;
                self.read.messages += 1;
            }
            OP_CHUNK => return self.chunk(&mut c),
            _ => {}
        }
        true
    }

    fn chunk(&mut self, c: &mut Cursor) -> bool {
        let (Some(_start), Some(_end), Some(size), Some(crc), Some(compression), Some(n)) =
            (c.u64(), c.u64(), c.u64(), c.u32(), c.string(), c.u64())
        else {
            return self.fail("a chunk header too short");
        };
        let Some(records) = usize::try_from(n).ok().and_then(|n| c.take(n)) else {
            return self.fail(&format!("a chunk's records ({n} bytes) beyond the record"));
        };
        let data = match compression.as_str() {
            "" => records.to_vec(),
            "zstd" => match zstd::decode_all(records) {
                Ok(d) => d,
                Err(e) => return self.fail(&format!("a chunk that does not decompress: {e}")),
            },
            other => return self.fail(&format!("compression {other} unknown to this reader")),
        };
        if data.len() as u64 != size {
            return self.fail(&format!(
                "a chunk of {} bytes, its header says {size}",
                data.len()
            ));
        }
        if crc != 0 && crc32fast::hash(&data) != crc {
            return self.fail("a chunk whose CRC does not match");
        }
        let mut inner = Cursor {
            data: &data,
            pos: 0,
        };
        while inner.pos < data.len() {
            let (Some(op), Some(len)) = (inner.take(1), inner.u64()) else {
                return self.fail("a record cut off inside a chunk");
            };
            let Some(body) = usize::try_from(len).ok().and_then(|n| inner.take(n)) else {
                return self.fail("a record cut off inside a chunk");
            };
            if !self.record(op[0], body) {
                return false;
            }
        }
        self.read.chunks += 1;
        true
    }

    fn fail(&mut self, why: &str) -> bool {
        self.read.error = Some(why.to_string());
        false
    }
}

/// Reads `bytes` record by record from the magic on, as far as they go.
pub fn read(bytes: &[u8]) -> SpecRead {
    let mut state = State::default();
    if bytes.get(..8) != Some(&MAGIC[..]) {
        state.fail("no MCAP magic");
        return state.read;
    }
    let mut c = Cursor {
        data: bytes,
        pos: 8,
    };
    while c.pos < bytes.len() {
        let start = c.pos as u64;
        let (Some(op), Some(len)) = (c.take(1), c.u64()) else {
            state.read.cut_at = Some(start);
            break;
        };
        if len > (bytes.len() - c.pos) as u64 {
            if len >= u64::MAX / 2 {
                state.fail(&format!(
                    "a record at byte {start} with length {len} (a placeholder)"
                ));
            } else {
                state.read.cut_at = Some(start);
            }
            break;
        }
        let Some(body) = c.take(len as usize) else {
            state.read.cut_at = Some(start);
            break;
        };
        if !state.record(op[0], body) {
            break;
        }
        if op[0] == OP_FOOTER {
            state.read.closed = bytes[c.pos..] == MAGIC[..];
            break;
        }
    }
    state.read.topics = state
        .channels
        .into_iter()
        .map(|(_, topic, n)| (topic, n))
        .collect();
    state.read
}

#[cfg(test)]
mod tests {
    use super::*;
    use push_node::record::McapRecorder;
    use push_proto::msg;

    fn recording(flush_every: usize, n: usize, finish: bool) -> Vec<u8> {
        let path = std::env::temp_dir().join(format!(
            "push-spec-{}-{flush_every}-{n}-{finish}.mcap",
            std::process::id()
        ));
        let mut rec = McapRecorder::create(&path).unwrap();
        for i in 0..n {
            let g = msg::Goal {
                x: i as f64,
                ..Default::default()
            };
            let topic = if i % 2 == 0 {
                "push/a/goal"
            } else {
                "push/b/goal"
            };
            rec.write(topic, &g, i as u64, i as u64).unwrap();
            if (i + 1) % flush_every == 0 {
                rec.flush().unwrap();
            }
        }
        if finish {
            rec.finish().unwrap();
        } else {
            rec.flush().unwrap();
            // As a killed logger: no summary, nothing more written (dropping would close it).
            std::mem::forget(rec);
        }
        let bytes = std::fs::read(&path).unwrap();
        let _ = std::fs::remove_file(&path);
        bytes
    }

    #[test]
    fn a_closed_recording_reads_whole_and_a_flushed_one_up_to_its_last_chunk() {
        let closed = read(&recording(10, 40, true));
        assert_eq!(closed.error, None);
        assert!(closed.closed && closed.cut_at.is_none(), "{closed:?}");
        assert_eq!(closed.messages, 40);
        assert_eq!(
            closed.topics,
            [
                ("push/a/goal".to_string(), 20),
                ("push/b/goal".to_string(), 20)
            ]
        );
        let bytes = recording(10, 40, false);
        let open = read(&bytes);
        assert_eq!((open.error, open.closed, open.messages), (None, false, 40));
        // Cut anywhere: never an error, only fewer messages.
        for cut in (8..bytes.len()).step_by(97) {
            let r = read(&bytes[..cut]);
            assert_eq!(r.error, None, "cut at {cut}");
            assert!(r.messages <= 40);
        }
    }

    /// A recording read while its logger writes (no flush yet): what is on disk is whole
    /// records only. With the `mcap` crate's seeking writer, the chunk being written reached the
    /// file as a placeholder header (length !0) as soon as the buffer spilled.
    #[test]
    fn a_live_recording_holds_no_chunk_before_the_chunk_is_whole() {
        let path = std::env::temp_dir().join(format!("push-spec-live-{}.mcap", std::process::id()));
        let mut rec = McapRecorder::create(&path).unwrap();
        let mut seen = 0;
        for i in 0..20_000u64 {
            let g = msg::Goal {
                x: (i as f64 * 0.37).sin(),
                y: (i as f64).sqrt(),
                ..Default::default()
            };
            rec.write("push/a/goal", &g, i, i).unwrap();
            if i % 1000 == 999 {
                let r = read(&std::fs::read(&path).unwrap());
                assert_eq!(r.error, None, "after {} messages", i + 1);
                assert!(r.messages >= seen);
                seen = r.messages;
            }
        }
        rec.finish().unwrap();
        let r = read(&std::fs::read(&path).unwrap());
        assert_eq!((r.error, r.closed, r.messages), (None, true, 20_000));
        let _ = std::fs::remove_file(&path);
    }

    #[test]
    fn a_placeholder_chunk_length_is_an_error() {
        let mut bytes = MAGIC.to_vec();
        bytes.push(OP_CHUNK);
        bytes.extend_from_slice(&u64::MAX.to_le_bytes());
        bytes.extend_from_slice(&[0; 40]);
        let r = read(&bytes);
        assert!(r.error.is_some_and(|e| e.contains("placeholder")));
    }
}
