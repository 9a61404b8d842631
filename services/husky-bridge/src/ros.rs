//! The ROS 2 messages the bridge speaks, as Rust structs with the ROS field names (so the JSON of
//! `pushctl bridge encode/decode` uses them too), serialised as CDR with the 4-byte encapsulation
//! header by the `cdr` crate (little-endian, alignment counted from after the header, strings with
//! their NUL, sequences with a u32 length): exactly the bytes rmw_zenoh and the DDS bridge carry.

use serde::de::{Error as _, SeqAccess, Visitor};
use serde::ser::SerializeTuple;
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use thiserror::Error;

/// A payload that is not the message it should be.
#[derive(Debug, Error)]
pub enum CdrError {
    /// The CDR could not be read or written.
    #[error("CDR: {0}")]
    Cdr(String),
    /// JSON for `bridge encode` that is not the message.
    #[error("JSON: {0}")]
    Json(String),
    /// A type the bridge does not know.
    #[error("unknown message type {0:?}; known: {1}")]
    UnknownType(String, String),
    /// Hex that is not hex.
    #[error("hex: {0}")]
    Hex(String),
}

/// builtin_interfaces/msg/Time
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Time {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds within the second.
    pub nanosec: u32,
}

impl Time {
    /// From Unix nanoseconds.
    pub fn from_ns(ns: u64) -> Self {
        Time {
            sec: (ns / 1_000_000_000).min(i32::MAX as u64) as i32,
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }

    /// To Unix nanoseconds (0 for a negative time).
    pub fn to_ns(&self) -> u64 {
        if self.sec < 0 {
            0
        } else {
            self.sec as u64 * 1_000_000_000 + self.nanosec as u64
        }
    }
}

/// std_msgs/msg/Header
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Header {
    /// Time stamp.
    pub stamp: Time,
    /// Frame.
    pub frame_id: String,
}

/// geometry_msgs/msg/Vector3
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Vector3 {
    /// x
    pub x: f64,
    /// y
    pub y: f64,
    /// z
    pub z: f64,
}

/// geometry_msgs/msg/Point
pub type Point = Vector3;

/// geometry_msgs/msg/Quaternion
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Quaternion {
    /// x
    pub x: f64,
    /// y
    pub y: f64,
    /// z
    pub z: f64,
    /// w
    pub w: f64,
}

impl Default for Quaternion {
    /// The identity (as ROS's default value).
    fn default() -> Self {
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

impl Quaternion {
    /// A rotation by `yaw` about z.
    pub fn from_yaw(yaw: f64) -> Self {
        let (s, c) = (yaw / 2.0).sin_cos();
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: s,
            w: c,
        }
    }

    /// Heading about z of the rotation (the direction of its x axis on the floor).
    pub fn yaw(&self) -> f64 {
        (2.0 * (self.w * self.z + self.x * self.y))
            .atan2(1.0 - 2.0 * (self.y * self.y + self.z * self.z))
    }
}

/// geometry_msgs/msg/Twist
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Twist {
    /// Linear velocity, m/s.
    pub linear: Vector3,
    /// Angular velocity, rad/s.
    pub angular: Vector3,
}

/// geometry_msgs/msg/TwistStamped
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TwistStamped {
    /// Header.
    pub header: Header,
    /// Twist.
    pub twist: Twist,
}

/// geometry_msgs/msg/Pose
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Pose {
    /// Position.
    pub position: Point,
    /// Orientation.
    pub orientation: Quaternion,
}

/// geometry_msgs/msg/PoseStamped
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PoseStamped {
    /// Header.
    pub header: Header,
    /// Pose.
    pub pose: Pose,
}

/// A row-major 6 × 6 covariance (`float64[36]`: a fixed array, no length on the wire).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Covariance(pub [f64; 36]);

impl Default for Covariance {
    fn default() -> Self {
        Covariance([0.0; 36])
    }
}

impl Serialize for Covariance {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut t = s.serialize_tuple(36)?;
        for v in &self.0 {
            t.serialize_element(v)?;
        }
        t.end()
    }
}

impl<'de> Deserialize<'de> for Covariance {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Covariance;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("36 numbers")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Covariance, A::Error> {
                let mut c = [0.0; 36];
                for (i, slot) in c.iter_mut().enumerate() {
                    *slot = seq
                        .next_element()?
                        .ok_or_else(|| A::Error::invalid_length(i, &self))?;
                }
                if seq.next_element::<f64>()?.is_some() {
                    return Err(A::Error::invalid_length(37, &self));
                }
                Ok(Covariance(c))
            }
        }
        d.deserialize_tuple(36, V)
    }
}

/// geometry_msgs/msg/PoseWithCovariance
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PoseWithCovariance {
    /// Pose.
    pub pose: Pose,
    /// Covariance of (x, y, z, rot x, rot y, rot z).
    pub covariance: Covariance,
}

/// geometry_msgs/msg/TwistWithCovariance
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TwistWithCovariance {
    /// Twist.
    pub twist: Twist,
    /// Covariance.
    pub covariance: Covariance,
}

/// nav_msgs/msg/Odometry
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Odometry {
    /// Header (frame of the pose).
    pub header: Header,
    /// Frame of the twist.
    pub child_frame_id: String,
    /// Pose.
    pub pose: PoseWithCovariance,
    /// Twist in the child frame.
    pub twist: TwistWithCovariance,
}

/// sensor_msgs/msg/LaserScan
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LaserScan {
    /// Header (frame of the scanner).
    pub header: Header,
    /// First beam angle, rad.
    pub angle_min: f32,
    /// Last beam angle, rad.
    pub angle_max: f32,
    /// Angle between beams, rad.
    pub angle_increment: f32,
    /// Time between beams, s.
    pub time_increment: f32,
    /// Time between scans, s.
    pub scan_time: f32,
    /// Shortest range, m.
    pub range_min: f32,
    /// Longest range, m.
    pub range_max: f32,
    /// Ranges, m.
    pub ranges: Vec<f32>,
    /// Intensities.
    pub intensities: Vec<f32>,
}

/// std_msgs/msg/Bool
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Bool {
    /// The value.
    pub data: bool,
}

/// A ROS message type the bridge knows.
pub trait RosMessage: Serialize + for<'de> Deserialize<'de> + Sized {
    /// `pkg/msg/Name`
    const TYPE: &'static str;
}

macro_rules! ros_types {
    ($($t:ty => $name:literal),* $(,)?) => {
        $(impl RosMessage for $t { const TYPE: &'static str = $name; })*
        /// Every message type `bridge encode/decode` accepts, in the ROS form.
        pub const TYPES: &[&str] = &[$($name),*];

        /// CDR of the message `type_name` given as JSON (ROS field names; missing fields are zero).
        pub fn json_to_cdr(type_name: &str, json: &str) -> Result<Vec<u8>, CdrError> {
            match type_name {
                $($name => to_cdr(&serde_json::from_str::<$t>(json).map_err(|e| CdrError::Json(e.to_string()))?),)*
                other => Err(CdrError::UnknownType(other.to_string(), TYPES.join(", "))),
            }
        }

        /// JSON of the CDR payload of message `type_name`.
        pub fn cdr_to_json(type_name: &str, bytes: &[u8]) -> Result<String, CdrError> {
            match type_name {
                $($name => serde_json::to_string_pretty(&from_cdr::<$t>(bytes)?).map_err(|e| CdrError::Json(e.to_string())),)*
                other => Err(CdrError::UnknownType(other.to_string(), TYPES.join(", "))),
            }
        }
    };
}

ros_types!(
    Twist => "geometry_msgs/msg/Twist",
    TwistStamped => "geometry_msgs/msg/TwistStamped",
    Odometry => "nav_msgs/msg/Odometry",
    LaserScan => "sensor_msgs/msg/LaserScan",
    PoseStamped => "geometry_msgs/msg/PoseStamped",
    Bool => "std_msgs/msg/Bool",
);

/// CDR (little-endian, with the encapsulation header) of a message.
pub fn to_cdr<M: Serialize>(m: &M) -> Result<Vec<u8>, CdrError> {
    cdr::serialize::<_, _, cdr::CdrLe>(m, cdr::Infinite).map_err(|e| CdrError::Cdr(e.to_string()))
}

/// A message from CDR (either byte order, as the encapsulation header says).
pub fn from_cdr<M: for<'de> Deserialize<'de>>(bytes: &[u8]) -> Result<M, CdrError> {
    // Bound the read by the payload so a bogus length cannot ask for more memory than was sent.
    cdr::deserialize_from::<_, M, _>(bytes, cdr::Bounded(bytes.len() as u64)).map_err(|e| match e {
        cdr::Error::SizeLimit | cdr::Error::Io(_) => CdrError::Cdr(format!(
            "the payload ({} bytes) ends before the message does",
            bytes.len()
        )),
        other => CdrError::Cdr(other.to_string()),
    })
}

/// Lower-case hex.
pub fn to_hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Bytes from hex (whitespace, `:` and a `0x` prefix allowed).
pub fn from_hex(text: &str) -> Result<Vec<u8>, CdrError> {
    let clean: String = text
        .trim()
        .trim_start_matches("0x")
        .chars()
        .filter(|c| !c.is_whitespace() && *c != ':')
        .collect();
    if !clean.len().is_multiple_of(2) {
        return Err(CdrError::Hex(format!(
            "odd number of digits ({})",
            clean.len()
        )));
    }
    (0..clean.len())
        .step_by(2)
        .map(|i| {
            u8::from_str_radix(&clean[i..i + 2], 16)
                .map_err(|_| CdrError::Hex(format!("{:?} is not a hex byte", &clean[i..i + 2])))
        })
        .collect()
}

#[cfg(test)]
mod json_tests {
    use super::*;

    #[test]
    fn json_fields_may_be_left_out_but_not_misspelled() {
        let twist = json_to_cdr("geometry_msgs/msg/Twist", r#"{"linear": {"x": 0.2}}"#).unwrap();
        let back: Twist = from_cdr(&twist).unwrap();
        assert_eq!((back.linear.x, back.angular.z), (0.2, 0.0));
        let e = json_to_cdr("geometry_msgs/msg/Twist", r#"{"linear": {"X": 0.2}}"#).unwrap_err();
        assert!(e.to_string().contains("unknown field `X`"), "{e}");
    }
}
