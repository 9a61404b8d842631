//! MCAP files of the stack's messages: one channel per key expression, the protobuf schema of
//! each message type (fully qualified name, encoding `protobuf`, the serialized FileDescriptorSet),
//! zstd chunks. Datasets, logger recordings and replays all use this format, so they open in
//! Foxglove and the `mcap` CLI.

use push_proto::descriptor::{Named, FILE_DESCRIPTOR_SET};
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::Path;
use thiserror::Error;

/// MCAP I/O errors.
#[derive(Debug, Error)]
pub enum RecordError {
    /// File system error.
    #[error("{path}: {source}")]
    Io {
        /// File.
        path: String,
        /// OS error.
        source: std::io::Error,
    },
    /// The MCAP library refused the file or a record.
    #[error("mcap {path}: {detail}")]
    Mcap {
        /// File.
        path: String,
        /// What the library said.
        detail: String,
    },
}

/// Writes messages to an MCAP file.
pub struct McapRecorder<W: Write + Seek> {
    writer: mcap::Writer<W>,
    path: String,
    schemas: HashMap<String, u16>,
    channels: HashMap<(String, String), (u16, u32)>,
    messages: u64,
}

impl McapRecorder<BufWriter<File>> {
    /// Creates (truncates) `path`.
    pub fn create(path: &Path) -> Result<Self, RecordError> {
        let p = path.display().to_string();
        let file = File::create(path).map_err(|source| RecordError::Io {
            path: p.clone(),
            source,
        })?;
        Self::new(BufWriter::new(file), p)
    }
}

impl<W: Write + Seek> McapRecorder<W> {
    /// Wraps a writer; `name` is used in error messages.
    pub fn new(w: W, name: String) -> Result<Self, RecordError> {
        let writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile("")
            .create(w)
            .map_err(|e| RecordError::Mcap {
                path: name.clone(),
                detail: e.to_string(),
            })?;
        Ok(McapRecorder {
            writer,
            path: name,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            messages: 0,
        })
    }

    fn err(&self, e: mcap::McapError) -> RecordError {
        RecordError::Mcap {
            path: self.path.clone(),
            detail: e.to_string(),
        }
    }

    /// The channel of `key` = (topic, schema name or ""), declared (with its schema) on first use;
    /// returns its id and the next sequence number, which it advances.
    fn next_on_channel(&mut self, key: (String, String)) -> Result<(u16, u32), RecordError> {
        if let Some(c) = self.channels.get_mut(&key) {
            let now = *c;
            c.1 = c.1.wrapping_add(1);
            return Ok(now);
        }
        let (schema_id, encoding) = if key.1.is_empty() {
            (0, "")
        } else {
            let id = match self.schemas.get(&key.1) {
                Some(&id) => id,
                None => {
                    let id = self
                        .writer
                        .add_schema(&key.1, "protobuf", FILE_DESCRIPTOR_SET)
                        .map_err(|e| self.err(e))?;
                    self.schemas.insert(key.1.clone(), id);
                    id
                }
            };
            (id, "protobuf")
        };
        let id = self
            .writer
            .add_channel(schema_id, &key.0, encoding, &BTreeMap::new())
            .map_err(|e| self.err(e))?;
        self.channels.insert(key, (id, 1));
        Ok((id, 0))
    }

    /// Writes a typed message on channel `topic`.
    pub fn write<M: prost::Message + Named>(
        &mut self,
        topic: &str,
        msg: &M,
        log_time_ns: u64,
        publish_time_ns: u64,
    ) -> Result<(), RecordError> {
        self.write_raw(
            topic,
            Some(M::FULL_NAME),
            &msg.encode_to_vec(),
            log_time_ns,
            publish_time_ns,
        )
    }

    /// Writes already-encoded bytes; `schema` is the protobuf type name, `None` for raw bytes of
    /// an unknown type (channel without schema).
    pub fn write_raw(
        &mut self,
        topic: &str,
        schema: Option<&str>,
        data: &[u8],
        log_time_ns: u64,
        publish_time_ns: u64,
    ) -> Result<(), RecordError> {
        let (id, seq) =
            self.next_on_channel((topic.to_string(), schema.unwrap_or("").to_string()))?;
        let header = mcap::records::MessageHeader {
            channel_id: id,
            sequence: seq,
            log_time: log_time_ns,
            publish_time: publish_time_ns,
        };
        self.writer
            .write_to_known_channel(&header, data)
            .map_err(|e| self.err(e))?;
        self.messages += 1;
        Ok(())
    }

    /// Writes a metadata record.
    pub fn metadata(
        &mut self,
        name: &str,
        entries: BTreeMap<String, String>,
    ) -> Result<(), RecordError> {
        let m = mcap::records::Metadata {
            name: name.to_string(),
            metadata: entries,
        };
        self.writer.write_metadata(&m).map_err(|e| self.err(e))
    }

    /// Messages written so far.
    pub fn messages(&self) -> u64 {
        self.messages
    }

    /// Ends the current chunk and flushes it to the file: everything written so far survives a
    /// crash from here on (the reader recovers it without the summary).
    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.writer.flush().map_err(|e| RecordError::Mcap {
            path: self.path.clone(),
            detail: e.to_string(),
        })
    }

    /// Writes the summary and closes the file.
    pub fn finish(mut self) -> Result<(), RecordError> {
        self.writer.finish().map_err(|e| RecordError::Mcap {
            path: self.path.clone(),
            detail: e.to_string(),
        })?;
        Ok(())
    }
}

/// One recorded message.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedMessage {
    /// Channel topic (the key expression).
    pub topic: String,
    /// Schema name (protobuf type), empty for raw channels.
    pub schema: String,
    /// Receipt time, ns.
    pub log_time: u64,
    /// Time from the message header, ns.
    pub publish_time: u64,
    /// Sequence within the channel.
    pub sequence: u32,
    /// Encoded payload.
    pub data: Vec<u8>,
}

fn recorded(m: mcap::Message<'_>) -> RecordedMessage {
    RecordedMessage {
        topic: m.channel.topic.clone(),
        schema: m
            .channel
            .schema
            .as_ref()
            .map(|s| s.name.clone())
            .unwrap_or_default(),
        log_time: m.log_time,
        publish_time: m.publish_time,
        sequence: m.sequence,
        data: m.data.into_owned(),
    }
}

/// Reads every message of an MCAP file, in file order.
pub fn read_messages(path: &Path) -> Result<Vec<RecordedMessage>, RecordError> {
    let p = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| RecordError::Io {
        path: p.clone(),
        source,
    })?;
    let stream = mcap::MessageStream::new(&bytes).map_err(|e| RecordError::Mcap {
        path: p.clone(),
        detail: e.to_string(),
    })?;
    let mut out = Vec::new();
    for m in stream {
        out.push(recorded(m.map_err(|e| RecordError::Mcap {
            path: p.clone(),
            detail: e.to_string(),
        })?));
    }
    Ok(out)
}

/// What a lenient read of a possibly cut-off file found.
#[derive(Debug, Clone, PartialEq)]
pub struct Recovered {
    /// Every message of the complete chunks, in file order.
    pub messages: Vec<RecordedMessage>,
    /// Why reading stopped before the end of a well-formed file (`None`: the file was whole).
    pub stopped: Option<String>,
}

/// Reads the messages of an MCAP file whose recording may have been cut off (no summary, no end
/// magic, a half-written last chunk): everything up to the first damaged record.
pub fn recover_messages(bytes: &[u8]) -> Recovered {
    let options = mcap::read::Options::IgnoreEndMagic.into();
    let stream = match mcap::MessageStream::new_with_options(bytes, options) {
        Ok(s) => s,
        Err(e) => {
            return Recovered {
                messages: Vec::new(),
                stopped: Some(e.to_string()),
            }
        }
    };
    let mut messages = Vec::new();
    for m in stream {
        match m {
            Ok(m) => messages.push(recorded(m)),
            Err(e) => {
                return Recovered {
                    messages,
                    stopped: Some(e.to_string()),
                }
            }
        }
    }
    Recovered {
        messages,
        stopped: None,
    }
}
