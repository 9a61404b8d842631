//! NatNet wire: round trips for every layout, bytes pinned against frames assembled by hand from
//! the layout, and a fuzz of truncated, oversized and random datagrams (errors, never a panic).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use push_mocap::natnet::*;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

fn body(id: i32, valid: bool) -> RigidBody {
    RigidBody {
        id,
        position: [0.5 * id as f32, 1.25, -2.0],
        orientation: [0.0, 0.38268343, 0.0, 0.9238795],
        mean_error: 0.0002,
        params: valid as i16,
    }
}

fn marker(id: i32) -> LabeledMarker {
    LabeledMarker {
        id: (1 << 16) | id,
        position: [0.1, 0.2 * id as f32, 0.3],
        size: 0.014,
        params: 0x04,
        residual: 0.0003,
    }
}

/// A frame with every section populated (assets and the precision timestamp only where the
/// layout has them).
fn full_frame(v: Version) -> FrameOfData {
    let newer = v.has_section_sizes();
    FrameOfData {
        frame_number: 123_456,
        marker_sets: vec![
            MarkerSet {
                name: "husky".into(),
                markers: vec![[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]],
            },
            MarkerSet {
                name: "all".into(),
                markers: vec![],
            },
        ],
        legacy_markers: vec![[1.0, 2.0, 3.0]],
        rigid_bodies: vec![body(1, true), body(2, false), body(7, true)],
        skeletons: vec![Skeleton {
            id: 3,
            bones: vec![body(65537, true), body(65538, true)],
        }],
        assets: if newer {
            vec![Asset {
                id: 9,
                rigid_bodies: vec![body(90, true)],
                markers: vec![marker(4)],
            }]
        } else {
            vec![]
        },
        labeled_markers: vec![marker(1), marker(2)],
        force_plates: vec![AnalogDevice {
            id: 1,
            channels: vec![vec![1.0, 2.0], vec![3.0]],
        }],
        devices: vec![AnalogDevice {
            id: 2,
            channels: vec![vec![], vec![0.5]],
        }],
        timecode: 0x0102_0304,
        timecode_sub: 7,
        timestamp: 1234.5678,
        stamp_camera_mid_exposure: 10_000_000,
        stamp_data_received: 10_020_000,
        stamp_transmit: 10_035_000,
        precision_timestamp: newer.then_some((1_700_000_000, 123_456)),
        params: 0x02,
    }
}

const LAYOUTS: [Version; 6] = [
    Version::V3_0,
    Version::V3_1,
    Version::new(3, 2),
    Version::V4_0,
    Version::V4_1,
    Version::new(4, 2),
];

#[test]
fn frames_round_trip_in_every_layout() {
    for v in LAYOUTS {
        let f = full_frame(v);
        let bytes = encode_frame(&f, v);
        let back = parse_frame_packet(&bytes, v).unwrap_or_else(|e| panic!("{v}: {e}"));
        assert_eq!(back, f, "{v}");
        assert!(back.tracked_models_changed());
        assert_eq!(
            back.rigid_bodies
                .iter()
                .filter(|b| b.tracking_valid())
                .count(),
            2
        );
        match parse_packet(&bytes, v) {
            Ok(Packet::Frame(g)) => assert_eq!(g, f),
            other => panic!("{v}: {other:?}"),
        }
    }
}

#[test]
fn layouts_differ_where_the_versions_do() {
    let f3 = encode_frame(&full_frame(Version::V3_1), Version::V3_1);
    let f40 = encode_frame(&full_frame(Version::V4_0), Version::V4_0);
    assert_eq!(f3, f40, "4.0 frames have the 3.x layout");
    let f41 = encode_frame(&full_frame(Version::V4_1), Version::V4_1);
    assert!(f41.len() > f40.len());
    // A 4.1 frame read as 3.x is garbage or an error, never a panic.
    let _ = parse_frame_packet(&f41, Version::V3_1);
}

/// Little-endian byte assembler for the hand-built references.
#[derive(Default)]
struct B(Vec<u8>);
impl B {
    fn i16(mut self, v: i16) -> Self {
        self.0.extend(v.to_le_bytes());
        self
    }
    fn i32(mut self, v: i32) -> Self {
        self.0.extend(v.to_le_bytes());
        self
    }
    fn u32(mut self, v: u32) -> Self {
        self.0.extend(v.to_le_bytes());
        self
    }
    fn u64(mut self, v: u64) -> Self {
        self.0.extend(v.to_le_bytes());
        self
    }
    fn f32s(mut self, v: &[f32]) -> Self {
        v.iter().for_each(|x| self.0.extend(x.to_le_bytes()));
        self
    }
    fn f64(mut self, v: f64) -> Self {
        self.0.extend(v.to_le_bytes());
        self
    }
    fn raw(mut self, v: &[u8]) -> Self {
        self.0.extend_from_slice(v);
        self
    }
}

fn one_body_frame(v: Version) -> FrameOfData {
    FrameOfData {
        frame_number: 42,
        rigid_bodies: vec![RigidBody {
            id: 5,
            position: [1.0, 0.5, -2.0],
            orientation: [0.0, 0.0, 0.0, 1.0],
            mean_error: 0.001,
            params: 1,
        }],
        timecode: 0,
        timecode_sub: 0,
        timestamp: 2.5,
        stamp_camera_mid_exposure: 100,
        stamp_data_received: 200,
        stamp_transmit: 300,
        precision_timestamp: v.has_section_sizes().then_some((11, 22)),
        params: 0,
        ..FrameOfData::default()
    }
}

fn body_bytes() -> Vec<u8> {
    B::default()
        .i32(5)
        .f32s(&[1.0, 0.5, -2.0])
        .f32s(&[0.0, 0.0, 0.0, 1.0])
        .f32s(&[0.001])
        .i16(1)
        .0
}

fn with_header(payload: Vec<u8>) -> Vec<u8> {
    B::default()
        .raw(&7u16.to_le_bytes())
        .raw(&(payload.len() as u16).to_le_bytes())
        .raw(&payload)
        .0
}

#[test]
fn encoder_bytes_match_the_layout_for_3x_and_4_0() {
    // frame number, then count for: marker sets, unlabeled markers, rigid bodies (+1 body),
    // skeletons, labeled markers, force plates, devices; suffix.
    let payload = B::default()
        .i32(42)
        .i32(0)
        .i32(0)
        .i32(1)
        .raw(&body_bytes())
        .i32(0)
        .i32(0)
        .i32(0)
        .i32(0)
        .u32(0)
        .u32(0)
        .f64(2.5)
        .u64(100)
        .u64(200)
        .u64(300)
        .i16(0)
        .i32(0)
        .0;
    let expected = with_header(payload);
    for v in [Version::V3_0, Version::V3_1, Version::V4_0] {
        assert_eq!(encode_frame(&one_body_frame(v), v), expected, "{v}");
    }
}

/// The 4.1 payload of `one_body_frame`, byte by byte: every section count, byte size, items;
/// assets between skeletons and labeled markers; the precision timestamp before the frame params.
/// `extra` bytes follow the body inside the rigid-body section (what a later version may add).
fn one_body_payload_4_1(extra: &[u8]) -> Vec<u8> {
    B::default()
        .i32(42)
        .i32(0)
        .i32(0) // marker sets
        .i32(0)
        .i32(0) // unlabeled
        .i32(1)
        .i32(38 + extra.len() as i32)
        .raw(&body_bytes())
        .raw(extra) // rigid bodies
        .i32(0)
        .i32(0) // skeletons
        .i32(0)
        .i32(0) // assets
        .i32(0)
        .i32(0) // labeled markers
        .i32(0)
        .i32(0) // force plates
        .i32(0)
        .i32(0) // devices
        .u32(0)
        .u32(0)
        .f64(2.5)
        .u64(100)
        .u64(200)
        .u64(300)
        .u32(11)
        .u32(22)
        .i16(0)
        .i32(0)
        .0
}

#[test]
fn encoder_bytes_match_the_layout_for_4_1() {
    assert_eq!(
        encode_frame(&one_body_frame(Version::V4_1), Version::V4_1),
        with_header(one_body_payload_4_1(&[]))
    );
}

#[test]
fn a_4_1_client_skips_what_a_later_server_adds_inside_a_section() {
    // A rigid-body section with 6 extra bytes after its one body (a field a later version added).
    let f = parse_frame_packet(&with_header(one_body_payload_4_1(&[9; 6])), Version::V4_1)
        .expect("parses");
    assert_eq!(f, one_body_frame(Version::V4_1));
}

fn model_def(v: Version) -> ModelDef {
    let names = v.major >= 4;
    let rb = |name: &str, id| RigidBodyDescription {
        name: name.into(),
        id,
        parent_id: -1,
        offset: [0.0, 0.1, 0.0],
        orientation: [0.0, 0.0, 0.0, 1.0],
        markers: (0..3)
            .map(|i| RigidBodyMarker {
                offset: [i as f32, 0.0, 0.0],
                active_label: i,
                name: if names {
                    format!("m{i}")
                } else {
                    String::new()
                },
            })
            .collect(),
    };
    let mut descriptions = vec![
        Description::MarkerSet {
            name: "husky".into(),
            markers: vec!["m0".into(), "m1".into()],
        },
        Description::RigidBody(rb("husky", 1)),
        Description::RigidBody(rb("box", 2)),
        Description::Skeleton {
            name: "person".into(),
            id: 4,
            bones: vec![rb("hip", 65537)],
        },
    ];
    if v.has_section_sizes() {
        descriptions.push(Description::Other {
            kind: 5,
            bytes: vec![1, 2, 3, 4],
        });
    }
    ModelDef { descriptions }
}

#[test]
fn model_definitions_round_trip_and_name_the_bodies() {
    for v in LAYOUTS {
        let m = model_def(v);
        let back = match parse_packet(&encode_model_def(&m, v), v) {
            Ok(Packet::ModelDef(d)) => d,
            other => panic!("{v}: {other:?}"),
        };
        assert_eq!(back, m, "{v}");
        let names: Vec<(&str, i32)> = back
            .rigid_bodies()
            .map(|r| (r.name.as_str(), r.id))
            .collect();
        assert_eq!(names, vec![("husky", 1), ("box", 2), ("hip", 65537)], "{v}");
    }
}

#[test]
fn server_info_round_trips() {
    let s = ServerInfo {
        app_name: "Motive".into(),
        app_version: [3, 1, 0, 0],
        natnet_version: [4, 1, 0, 0],
        connection: Some(ConnectionInfo {
            clock_hz: 10_000_000,
            data_port: 1511,
            multicast: true,
            multicast_group: MULTICAST_GROUP,
        }),
    };
    let bytes = encode_server_info(&s);
    assert_eq!(bytes.len(), 4 + 256 + 8 + 15);
    match parse_packet(&bytes, Version::V3_0) {
        Ok(Packet::ServerInfo(back)) => {
            assert_eq!(back, s);
            assert_eq!(back.version(), Version::V4_1);
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn every_truncation_is_an_error() {
    for v in LAYOUTS {
        let bytes = encode_frame(&full_frame(v), v);
        for len in 0..bytes.len() {
            assert!(
                parse_frame_packet(&bytes[..len], v).is_err(),
                "{v}: {len} of {} bytes parsed",
                bytes.len()
            );
            // The same, with the header's size fixed to match the shorter payload.
            if len >= 4 {
                let mut cut = bytes[..len].to_vec();
                cut[2..4].copy_from_slice(&((len - 4) as u16).to_le_bytes());
                assert!(
                    parse_frame_packet(&cut, v).is_err(),
                    "{v}: payload cut at {len}"
                );
            }
        }
    }
}

#[test]
fn oversized_counts_and_sizes_are_errors() {
    for v in [Version::V3_1, Version::V4_1] {
        let mut bytes = encode_frame(&full_frame(v), v);
        // The marker-set count right after the frame number.
        bytes[8..12].copy_from_slice(&i32::MAX.to_le_bytes());
        assert!(
            matches!(
                parse_frame_packet(&bytes, v),
                Err(NatNetError::BadCount { .. })
            ),
            "{v}"
        );
        bytes[8..12].copy_from_slice(&(-1i32).to_le_bytes());
        assert!(
            matches!(
                parse_frame_packet(&bytes, v),
                Err(NatNetError::BadCount { .. })
            ),
            "{v}"
        );
    }
    let mut bytes = encode_frame(&full_frame(Version::V4_1), Version::V4_1);
    bytes[12..16].copy_from_slice(&1_000_000i32.to_le_bytes()); // marker-set byte size
    assert!(parse_frame_packet(&bytes, Version::V4_1).is_err());
    assert!(matches!(
        parse_frame_packet(&[7, 0, 255, 255, 0], Version::V4_1),
        Err(NatNetError::Size { .. })
    ));
    assert!(matches!(
        parse_packet(&[7, 0, 0, 0], Version::new(2, 9)),
        Err(NatNetError::Version(2, 9))
    ));
    // Larger than any NatNet datagram (what a receive buffer of MAX_PACKET + 1 bytes reports).
    let mut big = encode_frame(&full_frame(Version::V4_1), Version::V4_1);
    big.resize(MAX_PACKET + 1, 0);
    assert!(matches!(
        parse_packet(&big, Version::V4_1),
        Err(NatNetError::Oversized(_))
    ));
}

#[test]
fn fuzz_random_and_mutated_datagrams_never_panic() {
    let mut rng = Pcg64::seed_from_u64(7);
    let valid: Vec<(Version, Vec<u8>)> = LAYOUTS
        .iter()
        .map(|&v| (v, encode_frame(&full_frame(v), v)))
        .collect();
    let mut errors = 0usize;
    let cases = 200_000;
    for i in 0..cases {
        let v = LAYOUTS[i % LAYOUTS.len()];
        let bytes: Vec<u8> = match i % 3 {
            // Random bytes behind a plausible header.
            0 => {
                let n = rng.random_range(0..700);
                let mut b: Vec<u8> = (0..n).map(|_| rng.random()).collect();
                if b.len() >= 4 {
                    b[0..2].copy_from_slice(&7u16.to_le_bytes());
                    b[2..4].copy_from_slice(&((n - 4) as u16).to_le_bytes());
                }
                b
            }
            // A valid frame with a few bytes flipped.
            1 => {
                let (_, base) = &valid[rng.random_range(0..valid.len())];
                let mut b = base.clone();
                for _ in 0..rng.random_range(1..6) {
                    let at = rng.random_range(4..b.len());
                    b[at] = rng.random();
                }
                b
            }
            // A valid frame cut or padded.
            _ => {
                let (_, base) = &valid[rng.random_range(0..valid.len())];
                let mut b = base.clone();
                if rng.random_bool(0.5) {
                    b.truncate(rng.random_range(0..b.len()));
                } else {
                    b.extend((0..rng.random_range(1..64)).map(|_| rng.random::<u8>()));
                }
                b
            }
        };
        if parse_packet(&bytes, v).is_err() {
            errors += 1;
        }
    }
    assert!(
        errors > cases / 3,
        "most random datagrams are errors: {errors} of {cases}"
    );
}
