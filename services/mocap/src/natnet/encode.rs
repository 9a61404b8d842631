//! Encoding NatNet datagrams in every layout: the inverse of [`super::parse`].

use super::*;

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
