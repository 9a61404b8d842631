//! Parsing NatNet datagrams: bounds-checked, never a panic, every count checked against the bytes
//! left before anything is allocated.

use super::*;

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
