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
        // Each chunk is built in memory and reaches the writer whole, as one record, when it
        // ends: with seeking (the crate's default) a chunk starts as a placeholder header whose
        // length (!0) is patched at its end, and a file read or cut before then (a live
        // recording, a killed logger) is one that Foxglove's readers refuse from that chunk on.
        let writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile("")
            .disable_seeking(true)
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
        self.next_on_channel_with(key, FILE_DESCRIPTOR_SET)
    }

    /// As [`Self::next_on_channel`], with the protobuf FileDescriptorSet that defines the schema
    /// when the channel is new.
    fn next_on_channel_with(
        &mut self,
        key: (String, String),
        descriptor_set: &[u8],
    ) -> Result<(u16, u32), RecordError> {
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
                        .add_schema(&key.1, "protobuf", descriptor_set)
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
        self.write_on((id, seq), data, log_time_ns, publish_time_ns)
    }

    /// Writes a protobuf message of a schema that is not ours (`schema`: its fully qualified
    /// name, `descriptor_set`: the serialized FileDescriptorSet that defines it), such as the
    /// Foxglove scene schemas. The schema is stored once, with the first message of its name.
    pub fn write_foreign(
        &mut self,
        topic: &str,
        schema: &str,
        descriptor_set: &[u8],
        data: &[u8],
        log_time_ns: u64,
        publish_time_ns: u64,
    ) -> Result<(), RecordError> {
        let (id, seq) =
            self.next_on_channel_with((topic.to_string(), schema.to_string()), descriptor_set)?;
        self.write_on((id, seq), data, log_time_ns, publish_time_ns)
    }

    fn write_on(
        &mut self,
        (id, seq): (u16, u32),
        data: &[u8],
        log_time_ns: u64,
        publish_time_ns: u64,
    ) -> Result<(), RecordError> {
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

/// Something wrong in a recording, and where.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Damage {
    /// Byte offset in the file where reading had got to (the damaged record ends at or before
    /// it).
    pub offset: u64,
    /// What is wrong.
    pub detail: String,
}

impl std::fmt::Display for Damage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "at byte {}: {}", self.offset, self.detail)
    }
}

/// What a read of a possibly damaged or cut-off file found.
#[derive(Debug, Clone, PartialEq)]
pub struct Recovered {
    /// Every message of the readable records, in file order.
    pub messages: Vec<RecordedMessage>,
    /// Metadata records (name → key/value pairs).
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// The file has a summary section (statistics, indexes): it was closed properly.
    pub has_summary: bool,
    /// Chunks or records that were skipped (a bad CRC, bad compression, a message on an unknown
    /// channel); reading went on after each.
    pub skipped: Vec<Damage>,
    /// Why reading stopped before the end of a well-formed file (`None`: it read to the end).
    pub stopped: Option<Damage>,
}

impl Recovered {
    /// Read to the end with nothing skipped.
    pub fn is_whole(&self) -> bool {
        self.skipped.is_empty() && self.stopped.is_none()
    }

    /// Every problem found, skipped ones first, as one line each.
    pub fn problems(&self) -> Vec<String> {
        self.skipped
            .iter()
            .chain(self.stopped.as_ref())
            .map(ToString::to_string)
            .collect()
    }
}

/// Largest uncompressed chunk a reader accepts (the writer's chunks are well under 1 MB; a
/// corrupt size field must not become an allocation of terabytes).
pub const MAX_CHUNK_BYTES: u64 = 256 << 20;

/// Reads every message of an MCAP file, in file order; any damage is an error (naming its
/// offset). [`read_recording`] keeps what is readable instead.
pub fn read_messages(path: &Path) -> Result<Vec<RecordedMessage>, RecordError> {
    let rec = read_recording(path)?;
    let problems = rec.problems();
    match problems.first() {
        None => Ok(rec.messages),
        Some(first) => Err(RecordError::Mcap {
            path: path.display().to_string(),
            detail: format!(
                "damaged ({} problems; first {first}); `pushctl log recover` keeps what is readable",
                problems.len()
            ),
        }),
    }
}

/// Reads a whole or damaged MCAP file: every readable message, and what was skipped or stopped
/// the read. Only a file that cannot be read, or is no MCAP file at all, is an error.
pub fn read_recording(path: &Path) -> Result<Recovered, RecordError> {
    let p = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| RecordError::Io {
        path: p.clone(),
        source,
    })?;
    if !bytes.starts_with(mcap::MAGIC) {
        return Err(RecordError::Mcap {
            path: p,
            detail: if bytes.is_empty() {
                "not an MCAP recording: the file is empty".into()
            } else {
                format!(
                    "not an MCAP recording: {} bytes without the MCAP magic",
                    bytes.len()
                )
            },
        });
    }
    Ok(read_records(&bytes, true))
}

/// [`read_recording`] of a file's bytes: a whole file is expected (its summary and end magic).
pub fn read_recording_bytes(bytes: &[u8]) -> Recovered {
    read_records(bytes, true)
}

/// Reads the messages of an MCAP file whose recording may have been cut off (no summary, no end
/// magic, a half-written last chunk) or damaged: everything readable, and what was not.
pub fn recover_messages(bytes: &[u8]) -> Recovered {
    read_records(bytes, false)
}

/// The channels and schemas seen so far, each with whether a CRC vouched for it.
#[derive(Default)]
struct Channels {
    schemas: HashMap<u16, (String, bool)>,
    channels: HashMap<u16, (String, String, bool)>,
    /// Messages read, each with whether a CRC vouched for it and its channel.
    messages: Vec<(RecordedMessage, bool)>,
    /// The data section's CRC was checked and matched.
    data_verified: bool,
}

/// The reader. Written on the `mcap` crate's sans-I/O linear reader because its message stream
/// has no bound on the sizes a file declares (one flipped byte in a chunk header made it
/// allocate 154 TB and abort) and stops at the first bad chunk: here every record is bounded by
/// the file's length, the data section's CRC is checked, and each chunk is decompressed here,
/// bounded by [`MAX_CHUNK_BYTES`] and checked against its CRC, so that a bad chunk is skipped
/// and the chunks after it are still read.
fn read_records(bytes: &[u8], whole_file: bool) -> Recovered {
    use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
    let mut out = Recovered {
        messages: Vec::new(),
        metadata: BTreeMap::new(),
        has_summary: false,
        skipped: Vec::new(),
        stopped: None,
    };
    if !bytes.starts_with(mcap::MAGIC) {
        out.stopped = Some(Damage {
            offset: 0,
            detail: "no MCAP magic".into(),
        });
        return out;
    }
    let options = LinearReaderOptions::default()
        .with_skip_end_magic(!whole_file)
        .with_emit_chunks(true)
        .with_validate_data_section_crc(true)
        .with_validate_summary_section_crc(true)
        .with_record_length_limit(bytes.len());
    let mut reader = LinearReader::new_with_options(options);
    let mut fed = 0usize;
    let mut seen = Channels::default();
    while let Some(event) = reader.next_event() {
        match event {
            Err(e) => {
                out.stopped = Some(Damage {
                    offset: fed as u64,
                    detail: e.to_string(),
                });
                break;
            }
            Ok(LinearReadEvent::ReadRequest(need)) => {
                let n = need.min(bytes.len() - fed);
                reader.insert(n).copy_from_slice(&bytes[fed..fed + n]);
                reader.notify_read(n);
                fed += n;
            }
            Ok(LinearReadEvent::Record { opcode, data }) => {
                let at = fed as u64;
                if let Err(detail) = take_record(opcode, data, &mut seen, &mut out, at, false) {
                    out.skipped.push(Damage { offset: at, detail });
                }
            }
        }
    }
    // A record outside a chunk is vouched for only by the data section's CRC, checked at its
    // end: without it (a cut-off or damaged file), such a record may be another one with a
    // flipped opcode, and what rests on it is left out.
    let unverified = seen.messages.iter().filter(|(_, v)| !v).count();
    if seen.data_verified || unverified == 0 {
        out.messages = seen.messages.into_iter().map(|(m, _)| m).collect();
    } else {
        out.skipped.push(Damage {
            offset: fed as u64,
            detail: format!(
                "{unverified} messages outside CRC-checked chunks left out: the data section's CRC could not be checked"
            ),
        });
        out.messages = seen
            .messages
            .into_iter()
            .filter_map(|(m, v)| v.then_some(m))
            .collect();
    }
    out
}

/// Takes one record: a chunk's records, a schema, a channel, a message or metadata (the other
/// kinds are the index and summary, which reading messages does not need).
fn take_record(
    opcode: u8,
    data: &[u8],
    seen: &mut Channels,
    out: &mut Recovered,
    at: u64,
    verified: bool,
) -> Result<(), String> {
    use mcap::records::{op, Record};
    if matches!(
        opcode,
        op::STATISTICS | op::CHUNK_INDEX | op::SUMMARY_OFFSET
    ) {
        out.has_summary = true;
    }
    if opcode == op::DATA_END {
        // The reader yields it only once the section's CRC matched (when the file has one).
        let crc = data
            .get(..4)
            .map_or(0, |b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]));
        seen.data_verified = crc != 0;
        return Ok(());
    }
    if !matches!(
        opcode,
        op::SCHEMA | op::CHANNEL | op::MESSAGE | op::CHUNK | op::METADATA
    ) {
        return Ok(());
    }
    let record = mcap::parse_record(opcode, data).map_err(|e| e.to_string())?;
    match record {
        // An unverified record never replaces a verified one.
        Record::Schema { header, .. }
            if verified || !seen.schemas.get(&header.id).is_some_and(|s| s.1) =>
        {
            seen.schemas.insert(header.id, (header.name, verified));
        }
        Record::Channel(c) => {
            let (schema, schema_ok) = match c.schema_id {
                0 => (String::new(), true),
                id => seen.schemas.get(&id).cloned().unwrap_or_default(),
            };
            if verified || !seen.channels.get(&c.id).is_some_and(|c| c.2) {
                seen.channels
                    .insert(c.id, (c.topic, schema, verified && schema_ok));
            }
        }
        Record::Message { header, data } => {
            let (topic, schema, channel_ok) = seen
                .channels
                .get(&header.channel_id)
                .cloned()
                .ok_or_else(|| format!("a message on unknown channel {}", header.channel_id))?;
            seen.messages.push((
                RecordedMessage {
                    topic,
                    schema,
                    log_time: header.log_time,
                    publish_time: header.publish_time,
                    sequence: header.sequence,
                    data: data.into_owned(),
                },
                verified && channel_ok,
            ));
        }
        Record::Metadata(m) => {
            out.metadata.insert(m.name, m.metadata);
        }
        Record::Chunk { header, data } => {
            let records = decompress_chunk(&header, &data)?;
            let checked = header.uncompressed_crc != 0;
            let mut rest = &records[..];
            while !rest.is_empty() {
                if rest.len() < 9 {
                    return Err("a chunk ends inside a record's header".into());
                }
                let opcode = rest[0];
                let mut len = [0u8; 8];
                len.copy_from_slice(&rest[1..9]);
                let len = u64::from_le_bytes(len);
                if len > (rest.len() - 9) as u64 {
                    return Err(format!(
                        "a record in a chunk declares {len} bytes, {} are left",
                        rest.len() - 9
                    ));
                }
                let (body, after) = rest[9..].split_at(len as usize);
                if opcode != op::CHUNK {
                    if let Err(detail) = take_record(opcode, body, seen, out, at, checked) {
                        out.skipped.push(Damage {
                            offset: at,
                            detail: format!("in a chunk: {detail}"),
                        });
                    }
                }
                rest = after;
            }
        }
        _ => {}
    }
    Ok(())
}

/// A chunk's records, decompressed within its declared size (at most [`MAX_CHUNK_BYTES`]) and
/// checked against its CRC.
fn decompress_chunk(header: &mcap::records::ChunkHeader, data: &[u8]) -> Result<Vec<u8>, String> {
    let size = header.uncompressed_size;
    if size > MAX_CHUNK_BYTES {
        return Err(format!(
            "a chunk declares {size} bytes uncompressed, more than the {MAX_CHUNK_BYTES} a chunk may hold"
        ));
    }
    let records = match header.compression.as_str() {
        "" => data.to_vec(),
        "zstd" => zstd::bulk::decompress(data, size as usize)
            .map_err(|e| format!("a chunk does not decompress: {e}"))?,
        other => {
            return Err(format!(
                "a chunk compressed with {other:?}, which is not supported"
            ))
        }
    };
    if records.len() as u64 != size {
        return Err(format!(
            "a chunk decompresses to {} bytes, its header says {size}",
            records.len()
        ));
    }
    if header.uncompressed_crc != 0 {
        let crc = crc32fast::hash(&records);
        if crc != header.uncompressed_crc {
            return Err(format!(
                "a chunk's CRC is {crc:#010x}, its header says {:#010x}",
                header.uncompressed_crc
            ));
        }
    }
    Ok(records)
}
