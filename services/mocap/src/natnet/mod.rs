//! The OptiTrack NatNet wire protocol, versions 3.x, 4.0 and 4.1 (and later 4.x, which keep the
//! 4.1 layout): packet header, server info, data descriptions (model definitions) and frame of
//! data, with an encoder for every layout.
//!
//! - this module: the protocol's types, message ids and constants;
//! - [`parse`]: datagram → [`Packet`] (what a client does);
//! - [`encode`]: the inverse, every layout (what a server does: the test server, the tests).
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

pub mod encode;
pub mod parse;

pub use encode::{encode_frame, encode_model_def, encode_request, encode_server_info};
pub use parse::{parse_frame_packet, parse_packet, split_packet};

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

/// A decoded datagram. (Not boxed: one per datagram, moved to its consumer, never stored.)
#[allow(clippy::large_enum_variant)]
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
