//! The OptiTrack NatNet wire protocol, versions 3.x, 4.0 and 4.1 (and later 4.x, which keep the
//! 4.1 layout): packet header, server info, data descriptions (model definitions) and frame of
//! data, with an encoder for every layout.
//!
//! Written by hand: no maintained Rust crate parses the three layouts (the crates on crates.io stop
//! at NatNet 3 or are unmaintained). The layouts follow NaturalPoint's NatNet SDK depacketization
//! (PacketClient / NatNetClient): little-endian, `i32` counts, NUL-terminated names, and from 4.1
//! on a byte size after each section's count so a client can skip what it does not understand.
//!
//! The parser never panics: every read is bounds-checked, every count is checked against the bytes
//! left before anything is allocated, and a bad packet is an [`NatNetError`]. The encoder is the
//! inverse of the parser (round trip: every field equal); the tests also pin its bytes against
//! frames assembled byte by byte from the layout.

use thiserror::Error;

/// Message ids of the packet header.
pub mod message {
    /// Client → server: connect.
    pub const CONNECT: u16 = 0;
    /// Server → client: server description (reply to CONNECT).
    pub const SERVER_INFO: u16 = 1;
    /// Client → server: a text request.
    pub const REQUEST: u16 = 2;
    /// Server → client: reply to a REQUEST.
    pub const RESPONSE: u16 = 3;
    /// Client → server: request the data descriptions.
    pub const REQUEST_MODELDEF: u16 = 4;
    /// Server → client: data descriptions.
    pub const MODELDEF: u16 = 5;
    /// Client → server: request one frame.
    pub const REQUEST_FRAMEOFDATA: u16 = 6;
    /// Server → client: one frame of data.
    pub const FRAMEOFDATA: u16 = 7;
    /// Either way: a text message.
    pub const MESSAGESTRING: u16 = 8;
    /// Client → server: disconnect.
    pub const DISCONNECT: u16 = 9;
    /// Client → server: keep-alive (unicast).
    pub const KEEPALIVE: u16 = 10;
    /// Server → client: the request was not understood.
    pub const UNRECOGNIZED_REQUEST: u16 = 100;
}

/// Default command port of a NatNet server.
pub const COMMAND_PORT: u16 = 1510;
/// Default data port.
pub const DATA_PORT: u16 = 1511;
/// Default multicast group of the data stream.
pub const MULTICAST_GROUP: [u8; 4] = [239, 255, 42, 99];
/// Length of the fixed name field of a sender description.
pub const NAME_LEN: usize = 256;
/// Largest datagram a NatNet server sends (the SDK's receive buffer).
pub const MAX_PACKET: usize = 65503;

/// Why a datagram was not understood.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum NatNetError {
    /// The datagram ends inside a field.
    #[error("truncated at byte {at}: needed {need} more bytes for {what}")]
    Truncated {
        /// Offset of the field.
        at: usize,
        /// Bytes the field needs.
        need: usize,
        /// The field.
        what: &'static str,
    },
    /// A count is negative or larger than the bytes left can hold.
    #[error("bad count {count} for {what} at byte {at}")]
    BadCount {
        /// The count as sent.
        count: i64,
        /// What was counted.
        what: &'static str,
        /// Offset of the count.
        at: usize,
    },
    /// The header's payload size disagrees with the datagram.
    #[error("payload size {declared} in the header, {actual} bytes in the datagram")]
    Size {
        /// Size in the header.
        declared: usize,
        /// Bytes after the header.
        actual: usize,
    },
    /// A datagram larger than a NatNet server sends (or cut by the receive buffer).
    #[error("datagram of {0} bytes exceeds the NatNet maximum of {MAX_PACKET}")]
    Oversized(usize),
    /// A NatNet version this parser does not speak.
    #[error("unsupported NatNet version {0}.{1} (3.x and 4.x are)")]
    Version(u8, u8),
    /// A name is not UTF-8 or has no terminating NUL.
    #[error("bad name at byte {0}")]
    Name(usize),
    /// A 4.1 section's declared byte size is not what its content needs.
    #[error("section {what}: {declared} bytes declared, {used} bytes of content")]
    Section {
        /// The section.
        what: &'static str,
        /// Size declared.
        declared: usize,
        /// Size its items took.
        used: usize,
    },
    /// A data description of a type this parser cannot skip (before 4.1 there are no sizes).
    #[error("data description type {0} cannot be skipped before NatNet 4.1")]
    Description(i32),
}

/// A NatNet protocol version (the bitstream version the server streams).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Version {
    /// Major version.
    pub major: u8,
    /// Minor version.
    pub minor: u8,
}

impl Version {
    /// NatNet 3.0 (Motive 2.x).
    pub const V3_0: Version = Version { major: 3, minor: 0 };
    /// NatNet 3.1 (Motive 2.1–2.3).
    pub const V3_1: Version = Version { major: 3, minor: 1 };
    /// NatNet 4.0 (Motive 3.0).
    pub const V4_0: Version = Version { major: 4, minor: 0 };
    /// NatNet 4.1 (Motive 3.1).
    pub const V4_1: Version = Version { major: 4, minor: 1 };

    /// `major.minor`
    pub const fn new(major: u8, minor: u8) -> Self {
        Version { major, minor }
    }

    /// Whether the parser speaks it.
    pub fn check(self) -> Result<Self, NatNetError> {
        if (3..=4).contains(&self.major) {
            Ok(self)
        } else {
            Err(NatNetError::Version(self.major, self.minor))
        }
    }

    /// 4.1 and later: a byte size after each section's count, the asset section and the precision
    /// timestamp.
    pub fn has_section_sizes(self) -> bool {
        (self.major == 4 && self.minor >= 1) || self.major > 4
    }

    /// 4.0 and later: rigid-body descriptions carry marker names.
    fn has_marker_names(self) -> bool {
        self.major >= 4
    }

    /// 4.2 and later: rigid-body descriptions carry an orientation offset.
    fn has_description_orientation(self) -> bool {
        (self.major == 4 && self.minor >= 2) || self.major > 4
    }
}

impl std::fmt::Display for Version {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}.{}", self.major, self.minor)
    }
}

impl std::str::FromStr for Version {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (a, b) = s.split_once('.').unwrap_or((s, "0"));
        let major = a
            .trim()
            .parse()
            .map_err(|_| format!("bad NatNet version {s:?}, expected e.g. 4.1"))?;
        let minor = b
            .trim()
            .split('.')
            .next()
            .unwrap_or("0")
            .parse()
            .map_err(|_| format!("bad NatNet version {s:?}, expected e.g. 4.1"))?;
        Version::new(major, minor)
            .check()
            .map_err(|e| e.to_string())
    }
}

/// A rigid body of a frame (also the layout of skeleton bones and asset rigid bodies).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RigidBody {
    /// Streaming id.
    pub id: i32,
    /// Position in the mocap frame, m.
    pub position: [f32; 3],
    /// Orientation quaternion (qx, qy, qz, qw), mocap frame.
    pub orientation: [f32; 4],
    /// Mean marker error, m.
    pub mean_error: f32,
    /// Flags; bit 0 = tracking valid.
    pub params: i16,
}

impl RigidBody {
    /// Bytes of one rigid body on the wire (NatNet 3 and later).
    pub const WIRE_LEN: usize = 4 + 12 + 16 + 4 + 2;

    /// Whether Motive tracked the body in this frame. A body with the flag clear is missing.
    pub fn tracking_valid(&self) -> bool {
        self.params & 0x01 != 0
    }
}

/// A named marker set with its marker positions.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MarkerSet {
    /// Model name.
    pub name: String,
    /// Marker positions.
    pub markers: Vec<[f32; 3]>,
}

/// A skeleton: an id and its bones.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Skeleton {
    /// Skeleton id.
    pub id: i32,
    /// Bones, in the rigid-body layout.
    pub bones: Vec<RigidBody>,
}

/// A labeled marker (also the layout of asset markers).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LabeledMarker {
    /// Model id << 16 | marker id.
    pub id: i32,
    /// Position, m.
    pub position: [f32; 3],
    /// Marker size, m.
    pub size: f32,
    /// Flags (occluded, point-cloud solved, model solved, ...).
    pub params: i16,
    /// Residual, m.
    pub residual: f32,
}

impl LabeledMarker {
    const WIRE_LEN: usize = 4 + 12 + 4 + 2 + 4;
}

/// A trained-markerset asset (NatNet 4.1 and later).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Asset {
    /// Asset id.
    pub id: i32,
    /// Its rigid bodies.
    pub rigid_bodies: Vec<RigidBody>,
    /// Its markers.
    pub markers: Vec<LabeledMarker>,
}

/// A force plate or analog device: an id and, per channel, the samples of this frame.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct AnalogDevice {
    /// Device id.
    pub id: i32,
    /// Channel samples.
    pub channels: Vec<Vec<f32>>,
}

/// One frame of data, every section of the layout.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FrameOfData {
    /// Frame number.
    pub frame_number: i32,
    /// Marker sets.
    pub marker_sets: Vec<MarkerSet>,
    /// Unlabeled ("other") markers.
    pub legacy_markers: Vec<[f32; 3]>,
    /// Rigid bodies.
    pub rigid_bodies: Vec<RigidBody>,
    /// Skeletons.
    pub skeletons: Vec<Skeleton>,
    /// Assets (4.1 and later; empty before).
    pub assets: Vec<Asset>,
    /// Labeled markers.
    pub labeled_markers: Vec<LabeledMarker>,
    /// Force plates.
    pub force_plates: Vec<AnalogDevice>,
    /// Other analog devices.
    pub devices: Vec<AnalogDevice>,
    /// SMPTE timecode.
    pub timecode: u32,
    /// Timecode subframe.
    pub timecode_sub: u32,
    /// Seconds since Motive started streaming.
    pub timestamp: f64,
    /// High-resolution clock at camera mid-exposure (ticks of the server's clock).
    pub stamp_camera_mid_exposure: u64,
    /// High-resolution clock when the camera data arrived.
    pub stamp_data_received: u64,
    /// High-resolution clock when the frame was sent.
    pub stamp_transmit: u64,
    /// Precision timestamp (seconds, fractional seconds), 4.1 and later.
    pub precision_timestamp: Option<(u32, u32)>,
    /// Frame flags: bit 0 recording, bit 1 tracked models changed.
    pub params: i16,
}

impl FrameOfData {
    /// Whether Motive's set of tracked models changed (a client asks for the descriptions again).
    pub fn tracked_models_changed(&self) -> bool {
        self.params & 0x02 != 0
    }

    /// Mocap latency from camera mid-exposure to transmit, seconds, given the server's clock rate.
    pub fn system_latency(&self, clock_hz: u64) -> Option<f64> {
        (clock_hz > 0
            && self.stamp_transmit >= self.stamp_camera_mid_exposure
            && self.stamp_camera_mid_exposure > 0)
            .then(|| {
                (self.stamp_transmit - self.stamp_camera_mid_exposure) as f64 / clock_hz as f64
            })
    }
}

/// A server's description (reply to CONNECT).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ServerInfo {
    /// Application name ("Motive").
    pub app_name: String,
    /// Application version.
    pub app_version: [u8; 4],
    /// NatNet version the server streams.
    pub natnet_version: [u8; 4],
    /// Connection details, sent by NatNet 3 and later servers.
    pub connection: Option<ConnectionInfo>,
}

impl ServerInfo {
    /// The streamed version.
    pub fn version(&self) -> Version {
        Version::new(self.natnet_version[0], self.natnet_version[1])
    }
}

/// The connection part of a server description.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ConnectionInfo {
    /// Ticks per second of the high-resolution timestamps.
    pub clock_hz: u64,
    /// Data port.
    pub data_port: u16,
    /// Whether the data stream is multicast.
    pub multicast: bool,
    /// Multicast group.
    pub multicast_group: [u8; 4],
}

/// A marker of a rigid-body description.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RigidBodyMarker {
    /// Offset from the body's pivot, m.
    pub offset: [f32; 3],
    /// Active marker label.
    pub active_label: i32,
    /// Name (4.0 and later; empty before).
    pub name: String,
}

/// A rigid-body description: the name behind a streaming id.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RigidBodyDescription {
    /// Name as set in Motive.
    pub name: String,
    /// Streaming id.
    pub id: i32,
    /// Parent id (-1 for none).
    pub parent_id: i32,
    /// Offset from the parent.
    pub offset: [f32; 3],
    /// Orientation offset (4.2 and later; identity before).
    pub orientation: [f32; 4],
    /// Markers.
    pub markers: Vec<RigidBodyMarker>,
}

/// A data description.
#[derive(Debug, Clone, PartialEq)]
pub enum Description {
    /// Type 0: a marker set and its marker names.
    MarkerSet {
        /// Name.
        name: String,
        /// Marker names.
        markers: Vec<String>,
    },
    /// Type 1: a rigid body.
    RigidBody(RigidBodyDescription),
    /// Type 2: a skeleton and its bones.
    Skeleton {
        /// Name.
        name: String,
        /// Id.
        id: i32,
        /// Bones.
        bones: Vec<RigidBodyDescription>,
    },
    /// Another type (force plate, device, camera, asset), skipped by its 4.1 byte size.
    Other {
        /// Type id.
        kind: i32,
        /// Its bytes.
        bytes: Vec<u8>,
    },
}

/// The data descriptions of a MODELDEF packet.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ModelDef {
    /// Descriptions in order.
    pub descriptions: Vec<Description>,
}

impl ModelDef {
    /// The rigid-body names and ids (skeleton bones included).
    pub fn rigid_bodies(&self) -> impl Iterator<Item = &RigidBodyDescription> {
        self.descriptions.iter().flat_map(|d| match d {
            Description::RigidBody(r) => std::slice::from_ref(r).iter(),
            Description::Skeleton { bones, .. } => bones.iter(),
            _ => [].iter(),
        })
    }
}

/// A decoded datagram.
#[derive(Debug, Clone, PartialEq)]
pub enum Packet {
    /// SERVER_INFO.
    ServerInfo(ServerInfo),
    /// FRAMEOFDATA.
    Frame(FrameOfData),
    /// MODELDEF.
    ModelDef(ModelDef),
    /// MESSAGESTRING or RESPONSE with text.
    Text(u16, String),
    /// A client request (CONNECT, REQUEST_MODELDEF, KEEPALIVE, ...) with its payload.
    Request(u16, Vec<u8>),
    /// UNRECOGNIZED_REQUEST.
    Unrecognized,
}

/// Bounds-checked little-endian reader over a datagram.
struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    fn new(buf: &'a [u8]) -> Self {
        Reader { buf, pos: 0 }
    }

    fn left(&self) -> usize {
        self.buf.len() - self.pos
    }

    fn take(&mut self, n: usize, what: &'static str) -> Result<&'a [u8], NatNetError> {
        if self.left() < n {
            return Err(NatNetError::Truncated {
                at: self.pos,
                need: n,
                what,
            });
        }
        let s = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn array<const N: usize>(&mut self, what: &'static str) -> Result<[u8; N], NatNetError> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(N, what)?);
        Ok(a)
    }

    fn u8(&mut self, what: &'static str) -> Result<u8, NatNetError> {
        Ok(self.array::<1>(what)?[0])
    }
    fn u16(&mut self, what: &'static str) -> Result<u16, NatNetError> {
        Ok(u16::from_le_bytes(self.array(what)?))
    }
    fn i16(&mut self, what: &'static str) -> Result<i16, NatNetError> {
        Ok(i16::from_le_bytes(self.array(what)?))
    }
    fn i32(&mut self, what: &'static str) -> Result<i32, NatNetError> {
        Ok(i32::from_le_bytes(self.array(what)?))
    }
    fn u32(&mut self, what: &'static str) -> Result<u32, NatNetError> {
        Ok(u32::from_le_bytes(self.array(what)?))
    }
    fn u64(&mut self, what: &'static str) -> Result<u64, NatNetError> {
        Ok(u64::from_le_bytes(self.array(what)?))
    }
    fn f32(&mut self, what: &'static str) -> Result<f32, NatNetError> {
        Ok(f32::from_le_bytes(self.array(what)?))
    }
    fn f64(&mut self, what: &'static str) -> Result<f64, NatNetError> {
        Ok(f64::from_le_bytes(self.array(what)?))
    }
    fn vec3(&mut self, what: &'static str) -> Result<[f32; 3], NatNetError> {
        Ok([self.f32(what)?, self.f32(what)?, self.f32(what)?])
    }
    fn quat(&mut self, what: &'static str) -> Result<[f32; 4], NatNetError> {
        Ok([
            self.f32(what)?,
            self.f32(what)?,
            self.f32(what)?,
            self.f32(what)?,
        ])
    }

    /// A count of items of at least `min_len` bytes each, checked against the bytes left.
    fn count(&mut self, min_len: usize, what: &'static str) -> Result<usize, NatNetError> {
        let at = self.pos;
        let n = self.i32(what)?;
        if n < 0 || (n as usize).saturating_mul(min_len) > self.left() {
            return Err(NatNetError::BadCount {
                count: n as i64,
                what,
                at,
            });
        }
        Ok(n as usize)
    }

    /// A NUL-terminated UTF-8 name.
    fn name(&mut self) -> Result<String, NatNetError> {
        let at = self.pos;
        let rest = &self.buf[self.pos..];
        let end = rest
            .iter()
            .position(|&b| b == 0)
            .ok_or(NatNetError::Name(at))?;
        let s = std::str::from_utf8(&rest[..end])
            .map_err(|_| NatNetError::Name(at))?
            .to_string();
        self.pos += end + 1;
        Ok(s)
    }

    /// A fixed-length, NUL-padded name field.
    fn fixed_name(&mut self, len: usize) -> Result<String, NatNetError> {
        let at = self.pos;
        let raw = self.take(len, "name")?;
        let end = raw.iter().position(|&b| b == 0).unwrap_or(len);
        std::str::from_utf8(&raw[..end])
            .map(str::to_string)
            .map_err(|_| NatNetError::Name(at))
    }

    /// In 4.1 and later, the byte size that follows a count; returns a reader over the section's
    /// remaining bytes and moves past them. Before 4.1, `None`: the caller reads in place.
    fn section(
        &mut self,
        version: Version,
        what: &'static str,
    ) -> Result<Option<Reader<'a>>, NatNetError> {
        if !version.has_section_sizes() {
            return Ok(None);
        }
        let at = self.pos;
        let size = self.i32(what)?;
        if size < 0 || size as usize > self.left() {
            return Err(NatNetError::BadCount {
                count: size as i64,
                what,
                at,
            });
        }
        Ok(Some(Reader::new(self.take(size as usize, what)?)))
    }
}

fn read_rigid_body(r: &mut Reader) -> Result<RigidBody, NatNetError> {
    Ok(RigidBody {
        id: r.i32("rigid body id")?,
        position: r.vec3("rigid body position")?,
        orientation: r.quat("rigid body orientation")?,
        mean_error: r.f32("rigid body error")?,
        params: r.i16("rigid body params")?,
    })
}

fn read_labeled_marker(r: &mut Reader) -> Result<LabeledMarker, NatNetError> {
    Ok(LabeledMarker {
        id: r.i32("marker id")?,
        position: r.vec3("marker position")?,
        size: r.f32("marker size")?,
        params: r.i16("marker params")?,
        residual: r.f32("marker residual")?,
    })
}

fn read_analog(r: &mut Reader, what: &'static str) -> Result<AnalogDevice, NatNetError> {
    let id = r.i32(what)?;
    let n = r.count(4, what)?;
    let mut channels = Vec::with_capacity(n);
    for _ in 0..n {
        let frames = r.count(4, what)?;
        let mut c = Vec::with_capacity(frames);
        for _ in 0..frames {
            c.push(r.f32(what)?);
        }
        channels.push(c);
    }
    Ok(AnalogDevice { id, channels })
}

/// Reads one section: count, (4.1) byte size, then `count` items. In 4.1 the items are read from
/// the sized bytes, and bytes after them (a later version's additions) are skipped.
fn read_section<'a, T>(
    r: &mut Reader<'a>,
    version: Version,
    min_len: usize,
    what: &'static str,
    mut item: impl FnMut(&mut Reader<'a>) -> Result<T, NatNetError>,
) -> Result<Vec<T>, NatNetError> {
    let n = r.count(min_len, what)?;
    let mut out = Vec::with_capacity(n);
    match r.section(version, what)? {
        Some(mut s) => {
            for _ in 0..n {
                out.push(item(&mut s)?);
            }
        }
        None => {
            for _ in 0..n {
                out.push(item(r)?);
            }
        }
    }
    Ok(out)
}

fn parse_frame(r: &mut Reader, v: Version) -> Result<FrameOfData, NatNetError> {
    let frame_number = r.i32("frame number")?;
    let marker_sets = read_section(r, v, 5, "marker sets", |r| {
        let name = r.name()?;
        let n = r.count(12, "markers")?;
        let mut markers = Vec::with_capacity(n);
        for _ in 0..n {
            markers.push(r.vec3("marker")?);
        }
        Ok(MarkerSet { name, markers })
    })?;
    let legacy_markers = read_section(r, v, 12, "unlabeled markers", |r| r.vec3("marker"))?;
    let rigid_bodies = read_section(r, v, RigidBody::WIRE_LEN, "rigid bodies", read_rigid_body)?;
    let skeletons = read_section(r, v, 8, "skeletons", |r| {
        let id = r.i32("skeleton id")?;
        let n = r.count(RigidBody::WIRE_LEN, "bones")?;
        let mut bones = Vec::with_capacity(n);
        for _ in 0..n {
            bones.push(read_rigid_body(r)?);
        }
        Ok(Skeleton { id, bones })
    })?;
    let assets = if v.has_section_sizes() {
        read_section(r, v, 12, "assets", |r| {
            let id = r.i32("asset id")?;
            let n = r.count(RigidBody::WIRE_LEN, "asset rigid bodies")?;
            let mut rigid_bodies = Vec::with_capacity(n);
            for _ in 0..n {
                rigid_bodies.push(read_rigid_body(r)?);
            }
            let m = r.count(LabeledMarker::WIRE_LEN, "asset markers")?;
            let mut markers = Vec::with_capacity(m);
            for _ in 0..m {
                markers.push(read_labeled_marker(r)?);
            }
            Ok(Asset {
                id,
                rigid_bodies,
                markers,
            })
        })?
    } else {
        Vec::new()
    };
    let labeled_markers = read_section(
        r,
        v,
        LabeledMarker::WIRE_LEN,
        "labeled markers",
        read_labeled_marker,
    )?;
    let force_plates = read_section(r, v, 8, "force plates", |r| read_analog(r, "force plate"))?;
    let devices = read_section(r, v, 8, "devices", |r| read_analog(r, "device"))?;
    let timecode = r.u32("timecode")?;
    let timecode_sub = r.u32("timecode sub")?;
    let timestamp = r.f64("timestamp")?;
    let stamp_camera_mid_exposure = r.u64("mid-exposure stamp")?;
    let stamp_data_received = r.u64("data-received stamp")?;
    let stamp_transmit = r.u64("transmit stamp")?;
    let precision_timestamp = if v.has_section_sizes() {
        Some((r.u32("precision timestamp")?, r.u32("precision timestamp")?))
    } else {
        None
    };
    let params = r.i16("frame params")?;
    let _end_of_data = r.i32("end-of-data tag")?;
    Ok(FrameOfData {
        frame_number,
        marker_sets,
        legacy_markers,
        rigid_bodies,
        skeletons,
        assets,
        labeled_markers,
        force_plates,
        devices,
        timecode,
        timecode_sub,
        timestamp,
        stamp_camera_mid_exposure,
        stamp_data_received,
        stamp_transmit,
        precision_timestamp,
        params,
    })
}

fn read_rigid_body_description(
    r: &mut Reader,
    v: Version,
) -> Result<RigidBodyDescription, NatNetError> {
    let name = r.name()?;
    let id = r.i32("description id")?;
    let parent_id = r.i32("parent id")?;
    let offset = r.vec3("offset")?;
    let orientation = if v.has_description_orientation() {
        r.quat("orientation offset")?
    } else {
        [0.0, 0.0, 0.0, 1.0]
    };
    let n = r.count(16, "description markers")?;
    let mut offsets = Vec::with_capacity(n);
    for _ in 0..n {
        offsets.push(r.vec3("marker offset")?);
    }
    let mut labels = Vec::with_capacity(n);
    for _ in 0..n {
        labels.push(r.i32("active label")?);
    }
    let mut markers = Vec::with_capacity(n);
    for (offset, active_label) in offsets.into_iter().zip(labels) {
        let name = if v.has_marker_names() {
            r.name()?
        } else {
            String::new()
        };
        markers.push(RigidBodyMarker {
            offset,
            active_label,
            name,
        });
    }
    Ok(RigidBodyDescription {
        name,
        id,
        parent_id,
        offset,
        orientation,
        markers,
    })
}

fn parse_model_def(r: &mut Reader, v: Version) -> Result<ModelDef, NatNetError> {
    let n = r.count(4, "descriptions")?;
    let mut descriptions = Vec::with_capacity(n);
    for _ in 0..n {
        let kind = r.i32("description type")?;
        let sized = r.section(v, "description")?;
        let d = match sized {
            Some(mut s) => {
                let d = parse_description(&mut s, v, kind)?;
                match d {
                    Some(d) => d,
                    None => Description::Other {
                        kind,
                        bytes: s.buf.to_vec(),
                    },
                }
            }
            None => parse_description(r, v, kind)?.ok_or(NatNetError::Description(kind))?,
        };
        descriptions.push(d);
    }
    Ok(ModelDef { descriptions })
}

/// Marker sets, rigid bodies and skeletons; `None` for other types.
fn parse_description(
    r: &mut Reader,
    v: Version,
    kind: i32,
) -> Result<Option<Description>, NatNetError> {
    Ok(Some(match kind {
        0 => {
            let name = r.name()?;
            let n = r.count(1, "marker names")?;
            let mut markers = Vec::with_capacity(n);
            for _ in 0..n {
                markers.push(r.name()?);
            }
            Description::MarkerSet { name, markers }
        }
        1 => Description::RigidBody(read_rigid_body_description(r, v)?),
        2 => {
            let name = r.name()?;
            let id = r.i32("skeleton id")?;
            let n = r.count(21, "bones")?;
            let mut bones = Vec::with_capacity(n);
            for _ in 0..n {
                bones.push(read_rigid_body_description(r, v)?);
            }
            Description::Skeleton { name, id, bones }
        }
        _ => return Ok(None),
    }))
}

fn parse_server_info(r: &mut Reader) -> Result<ServerInfo, NatNetError> {
    let app_name = r.fixed_name(NAME_LEN)?;
    let app_version = r.array::<4>("app version")?;
    let natnet_version = r.array::<4>("natnet version")?;
    let connection = if r.left() >= 15 {
        Some(ConnectionInfo {
            clock_hz: r.u64("clock")?,
            data_port: r.u16("data port")?,
            multicast: r.u8("multicast")? != 0,
            multicast_group: r.array::<4>("multicast group")?,
        })
    } else {
        None
    };
    Ok(ServerInfo {
        app_name,
        app_version,
        natnet_version,
        connection,
    })
}

/// The message id and payload of a datagram, with the header's size checked.
pub fn split_packet(datagram: &[u8]) -> Result<(u16, &[u8]), NatNetError> {
    if datagram.len() > MAX_PACKET {
        return Err(NatNetError::Oversized(datagram.len()));
    }
    let mut r = Reader::new(datagram);
    let id = r.u16("message id")?;
    let size = r.u16("payload size")? as usize;
    // Some servers pad datagrams; a payload shorter than declared is a truncation.
    if size > r.left() {
        return Err(NatNetError::Size {
            declared: size,
            actual: r.left(),
        });
    }
    Ok((id, &datagram[4..4 + size]))
}

/// Decodes one datagram sent by a server streaming `version` (the version from SERVER_INFO).
pub fn parse_packet(datagram: &[u8], version: Version) -> Result<Packet, NatNetError> {
    let version = version.check()?;
    let (id, payload) = split_packet(datagram)?;
    let mut r = Reader::new(payload);
    Ok(match id {
        message::FRAMEOFDATA => Packet::Frame(parse_frame(&mut r, version)?),
        message::SERVER_INFO => Packet::ServerInfo(parse_server_info(&mut r)?),
        message::MODELDEF => Packet::ModelDef(parse_model_def(&mut r, version)?),
        message::MESSAGESTRING | message::RESPONSE => {
            let text = payload.split(|&b| b == 0).next().unwrap_or_default();
            Packet::Text(id, String::from_utf8_lossy(text).into_owned())
        }
        message::UNRECOGNIZED_REQUEST => Packet::Unrecognized,
        other => Packet::Request(other, payload.to_vec()),
    })
}

/// Decodes a FRAMEOFDATA datagram; any other message is an error.
pub fn parse_frame_packet(datagram: &[u8], version: Version) -> Result<FrameOfData, NatNetError> {
    let version = version.check()?;
    let (id, payload) = split_packet(datagram)?;
    if id != message::FRAMEOFDATA {
        return Err(NatNetError::BadCount {
            count: id as i64,
            what: "message id (expected FRAMEOFDATA)",
            at: 0,
        });
    }
    parse_frame(&mut Reader::new(payload), version)
}

// ---------------------------------------------------------------------------------------------
// Encoder

/// Little-endian writer.
#[derive(Default)]
struct Writer {
    buf: Vec<u8>,
}

impl Writer {
    fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }
    fn u16(&mut self, v: u16) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn i16(&mut self, v: i16) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn i32(&mut self, v: i32) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn u32(&mut self, v: u32) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn f32(&mut self, v: f32) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    fn floats(&mut self, v: &[f32]) {
        v.iter().for_each(|x| self.f32(*x));
    }
    fn count(&mut self, n: usize) {
        self.i32(i32::try_from(n).unwrap_or(i32::MAX));
    }
    fn name(&mut self, s: &str) {
        // A NUL inside a name would end it early on the other side; names are cut there.
        self.buf.extend(s.bytes().take_while(|&b| b != 0));
        self.buf.push(0);
    }
    fn fixed_name(&mut self, s: &str, len: usize) {
        let bytes: Vec<u8> = s.bytes().take_while(|&b| b != 0).take(len - 1).collect();
        self.buf.extend_from_slice(&bytes);
        self.buf.resize(self.buf.len() + len - bytes.len(), 0);
    }

    /// A section: count, (4.1) byte size, items.
    fn section<T>(&mut self, v: Version, items: &[T], mut write: impl FnMut(&mut Writer, &T)) {
        self.count(items.len());
        let mut body = Writer::default();
        items.iter().for_each(|i| write(&mut body, i));
        if v.has_section_sizes() {
            self.count(body.buf.len());
        }
        self.buf.extend_from_slice(&body.buf);
    }
}

fn write_rigid_body(w: &mut Writer, b: &RigidBody) {
    w.i32(b.id);
    w.floats(&b.position);
    w.floats(&b.orientation);
    w.f32(b.mean_error);
    w.i16(b.params);
}

fn write_labeled_marker(w: &mut Writer, m: &LabeledMarker) {
    w.i32(m.id);
    w.floats(&m.position);
    w.f32(m.size);
    w.i16(m.params);
    w.f32(m.residual);
}

fn write_analog(w: &mut Writer, d: &AnalogDevice) {
    w.i32(d.id);
    w.count(d.channels.len());
    for c in &d.channels {
        w.count(c.len());
        w.floats(c);
    }
}

fn packet(id: u16, payload: Vec<u8>) -> Vec<u8> {
    let mut out = Vec::with_capacity(payload.len() + 4);
    out.extend_from_slice(&id.to_le_bytes());
    out.extend_from_slice(
        &u16::try_from(payload.len())
            .unwrap_or(u16::MAX)
            .to_le_bytes(),
    );
    out.extend_from_slice(&payload);
    out
}

/// Encodes a FRAMEOFDATA datagram in the layout of `v` (assets and the precision timestamp are
/// written from 4.1 on only; a missing precision timestamp is written as zeros).
pub fn encode_frame(f: &FrameOfData, v: Version) -> Vec<u8> {
    let mut w = Writer::default();
    w.i32(f.frame_number);
    w.section(v, &f.marker_sets, |w, m| {
        w.name(&m.name);
        w.count(m.markers.len());
        m.markers.iter().for_each(|p| w.floats(p));
    });
    w.section(v, &f.legacy_markers, |w, p| w.floats(p));
    w.section(v, &f.rigid_bodies, write_rigid_body);
    w.section(v, &f.skeletons, |w, s| {
        w.i32(s.id);
        w.count(s.bones.len());
        s.bones.iter().for_each(|b| write_rigid_body(w, b));
    });
    if v.has_section_sizes() {
        w.section(v, &f.assets, |w, a| {
            w.i32(a.id);
            w.count(a.rigid_bodies.len());
            a.rigid_bodies.iter().for_each(|b| write_rigid_body(w, b));
            w.count(a.markers.len());
            a.markers.iter().for_each(|m| write_labeled_marker(w, m));
        });
    }
    w.section(v, &f.labeled_markers, write_labeled_marker);
    w.section(v, &f.force_plates, write_analog);
    w.section(v, &f.devices, write_analog);
    w.u32(f.timecode);
    w.u32(f.timecode_sub);
    w.f64(f.timestamp);
    w.u64(f.stamp_camera_mid_exposure);
    w.u64(f.stamp_data_received);
    w.u64(f.stamp_transmit);
    if v.has_section_sizes() {
        let (s, frac) = f.precision_timestamp.unwrap_or((0, 0));
        w.u32(s);
        w.u32(frac);
    }
    w.i16(f.params);
    w.i32(0); // end-of-data tag
    packet(message::FRAMEOFDATA, w.buf)
}

/// Encodes a SERVER_INFO datagram (with the connection part when present).
pub fn encode_server_info(s: &ServerInfo) -> Vec<u8> {
    let mut w = Writer::default();
    w.fixed_name(&s.app_name, NAME_LEN);
    w.buf.extend_from_slice(&s.app_version);
    w.buf.extend_from_slice(&s.natnet_version);
    if let Some(c) = s.connection {
        w.u64(c.clock_hz);
        w.u16(c.data_port);
        w.u8(c.multicast as u8);
        w.buf.extend_from_slice(&c.multicast_group);
    }
    packet(message::SERVER_INFO, w.buf)
}

fn write_rigid_body_description(w: &mut Writer, d: &RigidBodyDescription, v: Version) {
    w.name(&d.name);
    w.i32(d.id);
    w.i32(d.parent_id);
    w.floats(&d.offset);
    if v.has_description_orientation() {
        w.floats(&d.orientation);
    }
    w.count(d.markers.len());
    d.markers.iter().for_each(|m| w.floats(&m.offset));
    d.markers.iter().for_each(|m| w.i32(m.active_label));
    if v.has_marker_names() {
        d.markers.iter().for_each(|m| w.name(&m.name));
    }
}

/// Encodes a MODELDEF datagram. `Other` descriptions are written only from 4.1 on (before, a
/// client could not skip them).
pub fn encode_model_def(m: &ModelDef, v: Version) -> Vec<u8> {
    let mut w = Writer::default();
    let kept: Vec<&Description> = m
        .descriptions
        .iter()
        .filter(|d| v.has_section_sizes() || !matches!(d, Description::Other { .. }))
        .collect();
    w.count(kept.len());
    for d in kept {
        let mut body = Writer::default();
        let kind = match d {
            Description::MarkerSet { name, markers } => {
                body.name(name);
                body.count(markers.len());
                markers.iter().for_each(|n| body.name(n));
                0
            }
            Description::RigidBody(r) => {
                write_rigid_body_description(&mut body, r, v);
                1
            }
            Description::Skeleton { name, id, bones } => {
                body.name(name);
                body.i32(*id);
                body.count(bones.len());
                bones
                    .iter()
                    .for_each(|b| write_rigid_body_description(&mut body, b, v));
                2
            }
            Description::Other { kind, bytes } => {
                body.buf.extend_from_slice(bytes);
                *kind
            }
        };
        w.i32(kind);
        if v.has_section_sizes() {
            w.count(body.buf.len());
        }
        w.buf.extend_from_slice(&body.buf);
    }
    packet(message::MODELDEF, w.buf)
}

/// A client request: CONNECT carries the client's sender description and the NatNet version it
/// asks for; the others carry nothing or a text.
pub fn encode_request(id: u16, text: &str) -> Vec<u8> {
    let mut w = Writer::default();
    match id {
        message::CONNECT => {
            w.fixed_name(text, NAME_LEN);
            w.buf.extend_from_slice(&[0, 1, 0, 0]); // client version
            w.buf.extend_from_slice(&[4, 1, 0, 0]); // NatNet version requested
        }
        message::REQUEST | message::MESSAGESTRING => w.name(text),
        _ => {}
    }
    packet(id, w.buf)
}
