//! The bridge's wire, pinned: CDR bytes of every message against references assembled here from
//! the ROS message definitions (alignment counted from after the encapsulation header), type
//! hashes against the ones a Jazzy install publishes, keys, liveliness tokens and attachments of
//! both conventions against fixed strings.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use push_husky_bridge::ros::*;
use push_husky_bridge::ros_zenoh::*;
use push_husky_bridge::typehash::{dds_type_name, rihs01, type_hash, Distro};

/// CDR assembler: little-endian, aligns each primitive to its size from the start of the data.
struct Cdr(Vec<u8>);
impl Cdr {
    fn new() -> Self {
        Cdr(vec![0x00, 0x01, 0x00, 0x00])
    }
    fn align(&mut self, n: usize) {
        while !(self.0.len() - 4).is_multiple_of(n) {
            self.0.push(0);
        }
    }
    fn u32(mut self, v: u32) -> Self {
        self.align(4);
        self.0.extend(v.to_le_bytes());
        self
    }
    fn i32(mut self, v: i32) -> Self {
        self.align(4);
        self.0.extend(v.to_le_bytes());
        self
    }
    fn f32(mut self, v: f32) -> Self {
        self.align(4);
        self.0.extend(v.to_le_bytes());
        self
    }
    fn f64(mut self, v: f64) -> Self {
        self.align(8);
        self.0.extend(v.to_le_bytes());
        self
    }
    fn string(self, s: &str) -> Self {
        let mut me = self.u32(s.len() as u32 + 1);
        me.0.extend(s.as_bytes());
        me.0.push(0);
        me
    }
    fn u8(mut self, v: u8) -> Self {
        self.0.push(v);
        self
    }
}

fn twist() -> Twist {
    Twist {
        linear: Vector3 {
            x: 0.2,
            y: 0.0,
            z: 0.0,
        },
        angular: Vector3 {
            x: 0.0,
            y: 0.0,
            z: -0.1,
        },
    }
}

fn twist_bytes(c: Cdr) -> Cdr {
    c.f64(0.2).f64(0.0).f64(0.0).f64(0.0).f64(0.0).f64(-0.1)
}

#[test]
fn twist_and_twist_stamped_bytes() {
    let expected = twist_bytes(Cdr::new()).0;
    assert_eq!(expected.len(), 52);
    assert_eq!(to_cdr(&twist()).expect("cdr"), expected);
    let ts = TwistStamped {
        header: Header {
            stamp: Time {
                sec: 1_700_000_000,
                nanosec: 5,
            },
            frame_id: "base_link".into(),
        },
        twist: twist(),
    };
    let expected = twist_bytes(Cdr::new().i32(1_700_000_000).u32(5).string("base_link")).0;
    assert_eq!(
        expected.len(),
        4 + 24 + 48,
        "the twist starts at 24 after 2 bytes of padding"
    );
    assert_eq!(to_cdr(&ts).expect("cdr"), expected);
    assert_eq!(from_cdr::<TwistStamped>(&expected).expect("decodes"), ts);
}

#[test]
fn odometry_bytes() {
    let mut o = Odometry {
        header: Header {
            stamp: Time {
                sec: 10,
                nanosec: 20,
            },
            frame_id: "odom".into(),
        },
        child_frame_id: "base_link".into(),
        ..Odometry::default()
    };
    o.pose.pose.position = Vector3 {
        x: 1.0,
        y: 2.0,
        z: 0.0,
    };
    o.pose.pose.orientation = Quaternion::from_yaw(0.5);
    o.pose.covariance.0[0] = 0.01;
    o.pose.covariance.0[35] = 0.02;
    o.twist.twist = twist();
    o.twist.covariance.0[7] = 0.03;
    let q = Quaternion::from_yaw(0.5);
    let mut c = Cdr::new()
        .i32(10)
        .u32(20)
        .string("odom")
        .string("base_link")
        .f64(1.0)
        .f64(2.0)
        .f64(0.0)
        .f64(q.x)
        .f64(q.y)
        .f64(q.z)
        .f64(q.w);
    for i in 0..36 {
        c = c.f64(o.pose.covariance.0[i]);
    }
    c = twist_bytes(c);
    for i in 0..36 {
        c = c.f64(o.twist.covariance.0[i]);
    }
    assert_eq!(c.0.len(), 4 + 720);
    assert_eq!(to_cdr(&o).expect("cdr"), c.0);
    assert_eq!(from_cdr::<Odometry>(&c.0).expect("decodes"), o);
    assert!((o.pose.pose.orientation.yaw() - 0.5).abs() < 1e-12);
}

#[test]
fn laser_scan_pose_stamped_and_bool_bytes() {
    let s = LaserScan {
        header: Header {
            stamp: Time { sec: 1, nanosec: 2 },
            frame_id: "laser".into(),
        },
        angle_min: -1.5,
        angle_max: 1.5,
        angle_increment: 1.0,
        time_increment: 0.0,
        scan_time: 0.1,
        range_min: 0.1,
        range_max: 30.0,
        ranges: vec![1.0, 2.0, f32::INFINITY, 4.0],
        intensities: vec![],
    };
    let mut c = Cdr::new()
        .i32(1)
        .u32(2)
        .string("laser")
        .f32(-1.5)
        .f32(1.5)
        .f32(1.0)
        .f32(0.0)
        .f32(0.1)
        .f32(0.1)
        .f32(30.0)
        .u32(4);
    for r in &s.ranges {
        c = c.f32(*r);
    }
    c = c.u32(0);
    assert_eq!(to_cdr(&s).expect("cdr"), c.0);
    assert_eq!(from_cdr::<LaserScan>(&c.0).expect("decodes"), s);

    let p = PoseStamped {
        header: Header {
            stamp: Time { sec: 3, nanosec: 4 },
            frame_id: "map".into(),
        },
        pose: Pose {
            position: Vector3 {
                x: 1.0,
                y: -2.0,
                z: 0.5,
            },
            orientation: Quaternion::default(),
        },
    };
    let c = Cdr::new()
        .i32(3)
        .u32(4)
        .string("map")
        .f64(1.0)
        .f64(-2.0)
        .f64(0.5)
        .f64(0.0)
        .f64(0.0)
        .f64(0.0)
        .f64(1.0);
    assert_eq!(c.0.len(), 4 + 16 + 56);
    assert_eq!(to_cdr(&p).expect("cdr"), c.0);

    assert_eq!(
        to_cdr(&Bool { data: true }).expect("cdr"),
        Cdr::new().u8(1).0
    );
    assert_eq!(
        from_cdr::<Bool>(&[0, 1, 0, 0, 0]).expect("decodes"),
        Bool { data: false }
    );
}

#[test]
fn big_endian_payloads_decode_too() {
    let mut be = vec![0x00, 0x00, 0x00, 0x00];
    for v in [0.2f64, 0.0, 0.0, 0.0, 0.0, -0.1] {
        be.extend(v.to_be_bytes());
    }
    assert_eq!(from_cdr::<Twist>(&be).expect("decodes"), twist());
}

#[test]
fn malformed_cdr_is_an_error() {
    let good = to_cdr(&LaserScan {
        ranges: vec![1.0; 10],
        ..LaserScan::default()
    })
    .expect("cdr");
    for len in 0..good.len() {
        assert!(
            from_cdr::<LaserScan>(&good[..len]).is_err(),
            "{len} bytes decoded"
        );
    }
    // A sequence claiming 2^31 floats in a short payload: an error, not an allocation.
    let mut huge = Cdr::new()
        .i32(0)
        .u32(0)
        .string("")
        .f32(0.0)
        .f32(0.0)
        .f32(0.0)
        .f32(0.0)
        .f32(0.0)
        .f32(0.0)
        .f32(0.0)
        .0;
    huge.extend((1u32 << 31).to_le_bytes());
    assert!(from_cdr::<LaserScan>(&huge).is_err());
    assert!(from_cdr::<Twist>(&[1, 2, 3]).is_err());
}

#[test]
fn type_hashes_match_the_published_ones() {
    let known = [
        (
            "std_msgs/msg/String",
            "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
        ),
        (
            "std_msgs/msg/Bool",
            "RIHS01_feb91e995ff9ebd09c0cb3d2aed18b11077585839fb5db80193b62d74528f6c9",
        ),
        (
            "geometry_msgs/msg/Twist",
            "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a",
        ),
        (
            "geometry_msgs/msg/TwistStamped",
            "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64",
        ),
        (
            "nav_msgs/msg/Odometry",
            "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
        ),
        (
            "geometry_msgs/msg/PoseStamped",
            "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
        ),
        (
            "sensor_msgs/msg/LaserScan",
            "RIHS01_64c191398013af96509d518dac71d5164f9382553fce5c1f8cca5be7924bd828",
        ),
    ];
    for (t, h) in known {
        assert_eq!(rihs01(t).as_deref(), Some(h), "{t}");
        assert_eq!(type_hash(t, Distro::Jazzy).as_deref(), Some(h));
        assert_eq!(
            type_hash(t, Distro::Humble).as_deref(),
            Some("TypeHashNotSupported")
        );
    }
    assert_eq!(rihs01("foo_msgs/msg/Bar"), None);
    assert_eq!(
        dds_type_name("nav_msgs/msg/Odometry").as_deref(),
        Some("nav_msgs::msg::dds_::Odometry_")
    );
    assert_eq!(dds_type_name("Odometry"), None);
}

fn naming(convention: Convention, distro: Distro) -> Naming {
    Naming {
        convention,
        distro,
        domain: 0,
        namespace: "/a200_0000".into(),
        key_prefix: String::new(),
    }
}

#[test]
fn keys_of_both_conventions() {
    let jazzy = naming(Convention::RmwZenoh, Distro::Jazzy);
    assert_eq!(
        jazzy.topic_key("cmd_vel", "geometry_msgs/msg/TwistStamped").expect("key"),
        "0/a200_0000/cmd_vel/geometry_msgs::msg::dds_::TwistStamped_/RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64"
    );
    assert_eq!(
        jazzy
            .subscribe_key("platform/odom/filtered", "nav_msgs/msg/Odometry")
            .expect("key"),
        "0/a200_0000/platform/odom/filtered/nav_msgs::msg::dds_::Odometry_/*"
    );
    let humble = Naming {
        domain: 7,
        ..naming(Convention::RmwZenoh, Distro::Humble)
    };
    assert_eq!(
        humble
            .topic_key("cmd_vel", "geometry_msgs/msg/Twist")
            .expect("key"),
        "7/a200_0000/cmd_vel/geometry_msgs::msg::dds_::Twist_/TypeHashNotSupported"
    );
    assert_eq!(
        humble
            .topic_key("/cmd_vel", "geometry_msgs/msg/Twist")
            .expect("key"),
        "7/cmd_vel/geometry_msgs::msg::dds_::Twist_/TypeHashNotSupported",
        "absolute topic"
    );
    let dds = naming(Convention::Ros2Dds, Distro::Humble);
    assert_eq!(
        dds.topic_key("cmd_vel", "geometry_msgs/msg/Twist")
            .expect("key"),
        "a200_0000/cmd_vel"
    );
    assert_eq!(
        dds.subscribe_key("sensors/lidar2d_0/scan", "sensor_msgs/msg/LaserScan")
            .expect("key"),
        "a200_0000/sensors/lidar2d_0/scan"
    );
    let prefixed = Naming {
        key_prefix: "husky".into(),
        ..dds
    };
    assert_eq!(
        prefixed
            .topic_key("cmd_vel", "geometry_msgs/msg/Twist")
            .expect("key"),
        "husky/a200_0000/cmd_vel"
    );
    assert!(jazzy
        .topic_key("cmd vel", "geometry_msgs/msg/Twist")
        .is_err());
    assert!(jazzy.topic_key("cmd_vel", "foo/msg/Bar").is_err());
}

#[test]
fn liveliness_tokens_and_attachment() {
    let id = NodeIdentity {
        domain: 0,
        zid: "1a2b3c".into(),
        node_id: 0,
        namespace: "/a200_0000".into(),
        name: "push_husky_bridge".into(),
    };
    assert_eq!(
        id.node_token(),
        "@ros2_lv/0/1a2b3c/0/0/NN/%/%a200_0000/push_husky_bridge"
    );
    assert_eq!(
        id.entity_token(EntityKind::Publisher, 1, "/a200_0000/cmd_vel", "geometry_msgs/msg/Twist", Distro::Jazzy).expect("token"),
        "@ros2_lv/0/1a2b3c/0/1/MP/%/%a200_0000/push_husky_bridge/%a200_0000%cmd_vel/geometry_msgs::msg::dds_::Twist_/RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a/::,10:,:,:,,"
    );
    assert_eq!(
        id.entity_token(EntityKind::Subscription, 2, "/a200_0000/platform/emergency_stop", "std_msgs/msg/Bool", Distro::Humble).expect("token"),
        "@ros2_lv/0/1a2b3c/0/2/MS/%/%a200_0000/push_husky_bridge/%a200_0000%platform%emergency_stop/std_msgs::msg::dds_::Bool_/TypeHashNotSupported/::,10:,:,:,,"
    );
    let a = Attachment {
        sequence_number: 3,
        source_timestamp: 1_700_000_000_123_456_789,
        gid: [0xab; 16],
    };
    let mut expected = vec![3, 0, 0, 0, 0, 0, 0, 0];
    expected.extend(1_700_000_000_123_456_789i64.to_le_bytes());
    expected.push(16);
    expected.extend([0xab; 16]);
    assert_eq!(a.encode().to_vec(), expected);
    assert_eq!(Attachment::decode(&expected), Ok(a));
    assert!(Attachment::decode(&expected[..32]).is_err());
    assert_eq!(
        qualify("/a200_0000", "cmd_vel").expect("name"),
        "/a200_0000/cmd_vel"
    );
    assert_eq!(qualify("", "cmd_vel").expect("name"), "/cmd_vel");
    assert_eq!(mangle("/"), "%");
}

#[test]
fn json_tools_round_trip() {
    let hex = to_hex(
        &json_to_cdr(
            "geometry_msgs/msg/Twist",
            r#"{"linear": {"x": 0.2}, "angular": {"z": -0.1}}"#,
        )
        .expect("encodes"),
    );
    assert_eq!(hex, to_hex(&to_cdr(&twist()).expect("cdr")));
    assert!(hex.starts_with("00010000"));
    let json =
        cdr_to_json("geometry_msgs/msg/Twist", &from_hex(&hex).expect("hex")).expect("decodes");
    let back: Twist = serde_json::from_str(&json).expect("json");
    assert_eq!(back, twist());
    let stamped = json_to_cdr("geometry_msgs/msg/TwistStamped", r#"{"header": {"stamp": {"sec": 5, "nanosec": 7}, "frame_id": "base_link"}, "twist": {"linear": {"x": 0.1}}}"#).expect("encodes");
    let t: TwistStamped = from_cdr(&stamped).expect("decodes");
    assert_eq!(
        (t.header.stamp.sec, t.header.stamp.nanosec, t.twist.linear.x),
        (5, 7, 0.1)
    );
    assert!(json_to_cdr("geometry_msgs/msg/Wrench", "{}").is_err());
    assert!(json_to_cdr("geometry_msgs/msg/Twist", "{\"linear\": 3}").is_err());
    assert!(from_hex("0g").is_err() && from_hex("abc").is_err());
    let odom = json_to_cdr("nav_msgs/msg/Odometry", r#"{"pose": {"covariance": [1,0,0,0,0,0, 0,1,0,0,0,0, 0,0,1,0,0,0, 0,0,0,1,0,0, 0,0,0,0,1,0, 0,0,0,0,0,1]}}"#).expect("encodes");
    assert_eq!(
        odom.len(),
        4 + 720 - 16,
        "empty frame ids: the pose starts at 24, not 40"
    );
    assert!(
        json_to_cdr(
            "nav_msgs/msg/Odometry",
            r#"{"pose": {"covariance": [1, 2]}}"#
        )
        .is_err(),
        "36 values"
    );
}
