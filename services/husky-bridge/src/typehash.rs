//! ROS 2 type names and type hashes. From Iron on (Jazzy, Kilted, Rolling) a topic's type carries
//! the REP-2011 hash `RIHS01_<sha256>` of its type description, and rmw_zenoh puts it in the key;
//! Humble's rmw_zenoh writes `TypeHashNotSupported`.
//!
//! The hash is computed here the way rosidl does: the type description and every type it refers
//! to (sorted by name), each field with its type id, capacity, string capacity and nested type
//! name (no default values), serialised as JSON with `", "` and `": "` separators, then SHA-256.
//! The tests pin the results against the hashes a Jazzy install publishes.

use sha2::{Digest, Sha256};
use std::collections::BTreeSet;

/// Which ROS 2 distribution the robot runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Distro {
    /// Humble: no type hashes; `cmd_vel` is a Twist.
    Humble,
    /// Jazzy (and later): RIHS01 type hashes; `cmd_vel` is a TwistStamped.
    Jazzy,
}

impl std::str::FromStr for Distro {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "humble" => Ok(Distro::Humble),
            "jazzy" | "kilted" | "rolling" => Ok(Distro::Jazzy),
            other => Err(format!(
                "unknown ROS 2 distribution {other:?} (humble, jazzy, kilted, rolling)"
            )),
        }
    }
}

// type_description_interfaces/msg/FieldType ids.
const NESTED: u8 = 1;
const INT32: u8 = 6;
const UINT32: u8 = 7;
const FLOAT: u8 = 10;
const DOUBLE: u8 = 11;
const BOOLEAN: u8 = 15;
const STRING: u8 = 17;
/// Offset of a fixed-size array of a type.
const ARRAY: u8 = 48;
/// Offset of an unbounded sequence of a type.
const SEQUENCE: u8 = 144;

/// One field of a type description.
#[derive(Debug, Clone, Copy)]
struct Field {
    name: &'static str,
    type_id: u8,
    capacity: u32,
    nested: &'static str,
}

const fn f(name: &'static str, type_id: u8) -> Field {
    Field {
        name,
        type_id,
        capacity: 0,
        nested: "",
    }
}

const fn nested(name: &'static str, ty: &'static str) -> Field {
    Field {
        name,
        type_id: NESTED,
        capacity: 0,
        nested: ty,
    }
}

const XYZ: &[Field] = &[f("x", DOUBLE), f("y", DOUBLE), f("z", DOUBLE)];
const COVARIANCE: Field = Field {
    name: "covariance",
    type_id: DOUBLE + ARRAY,
    capacity: 36,
    nested: "",
};

/// The fields of every type the bridge uses (from the .msg definitions).
static TYPES: &[(&str, &[Field])] = &[
    (
        "builtin_interfaces/msg/Time",
        &[f("sec", INT32), f("nanosec", UINT32)],
    ),
    (
        "std_msgs/msg/Header",
        &[
            nested("stamp", "builtin_interfaces/msg/Time"),
            f("frame_id", STRING),
        ],
    ),
    ("std_msgs/msg/Bool", &[f("data", BOOLEAN)]),
    ("std_msgs/msg/String", &[f("data", STRING)]),
    ("geometry_msgs/msg/Vector3", XYZ),
    ("geometry_msgs/msg/Point", XYZ),
    (
        "geometry_msgs/msg/Quaternion",
        &[
            f("x", DOUBLE),
            f("y", DOUBLE),
            f("z", DOUBLE),
            f("w", DOUBLE),
        ],
    ),
    (
        "geometry_msgs/msg/Twist",
        &[
            nested("linear", "geometry_msgs/msg/Vector3"),
            nested("angular", "geometry_msgs/msg/Vector3"),
        ],
    ),
    (
        "geometry_msgs/msg/TwistStamped",
        &[
            nested("header", "std_msgs/msg/Header"),
            nested("twist", "geometry_msgs/msg/Twist"),
        ],
    ),
    (
        "geometry_msgs/msg/Pose",
        &[
            nested("position", "geometry_msgs/msg/Point"),
            nested("orientation", "geometry_msgs/msg/Quaternion"),
        ],
    ),
    (
        "geometry_msgs/msg/PoseStamped",
        &[
            nested("header", "std_msgs/msg/Header"),
            nested("pose", "geometry_msgs/msg/Pose"),
        ],
    ),
    (
        "geometry_msgs/msg/PoseWithCovariance",
        &[nested("pose", "geometry_msgs/msg/Pose"), COVARIANCE],
    ),
    (
        "geometry_msgs/msg/TwistWithCovariance",
        &[nested("twist", "geometry_msgs/msg/Twist"), COVARIANCE],
    ),
    (
        "nav_msgs/msg/Odometry",
        &[
            nested("header", "std_msgs/msg/Header"),
            f("child_frame_id", STRING),
            nested("pose", "geometry_msgs/msg/PoseWithCovariance"),
            nested("twist", "geometry_msgs/msg/TwistWithCovariance"),
        ],
    ),
    (
        "sensor_msgs/msg/LaserScan",
        &[
            nested("header", "std_msgs/msg/Header"),
            f("angle_min", FLOAT),
            f("angle_max", FLOAT),
            f("angle_increment", FLOAT),
            f("time_increment", FLOAT),
            f("scan_time", FLOAT),
            f("range_min", FLOAT),
            f("range_max", FLOAT),
            f("ranges", FLOAT + SEQUENCE),
            f("intensities", FLOAT + SEQUENCE),
        ],
    ),
];

fn fields_of(type_name: &str) -> Option<&'static [Field]> {
    TYPES.iter().find(|(n, _)| *n == type_name).map(|(_, f)| *f)
}

fn json_string(s: &str) -> String {
    // Type and field names are ASCII identifiers and '/'; nothing needs escaping, but be exact.
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if (c as u32) < 0x20 || !c.is_ascii() => {
                out.push_str(&format!("\\u{:04x}", c as u32))
            }
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

fn description_json(type_name: &str, fields: &[Field]) -> String {
    let fields: Vec<String> = fields
        .iter()
        .map(|fl| {
            format!(
                "{{\"name\": {}, \"type\": {{\"type_id\": {}, \"capacity\": {}, \"string_capacity\": 0, \"nested_type_name\": {}}}}}",
                json_string(fl.name),
                fl.type_id,
                fl.capacity,
                json_string(fl.nested)
            )
        })
        .collect();
    format!(
        "{{\"type_name\": {}, \"fields\": [{}]}}",
        json_string(type_name),
        fields.join(", ")
    )
}

fn referenced(type_name: &str, acc: &mut BTreeSet<&'static str>) {
    for fl in fields_of(type_name).unwrap_or_default() {
        if !fl.nested.is_empty() && acc.insert(fl.nested) {
            referenced(fl.nested, acc);
        }
    }
}

/// The hashable JSON of a type (REP-2011), or `None` for a type the bridge does not know.
pub fn hashable_json(type_name: &str) -> Option<String> {
    let fields = fields_of(type_name)?;
    let mut refs = BTreeSet::new();
    referenced(type_name, &mut refs);
    let refs: Vec<String> = refs
        .iter()
        .filter_map(|r| fields_of(r).map(|f| description_json(r, f)))
        .collect();
    Some(format!(
        "{{\"type_description\": {}, \"referenced_type_descriptions\": [{}]}}",
        description_json(type_name, fields),
        refs.join(", ")
    ))
}

/// `RIHS01_<sha256 hex>` of a type.
pub fn rihs01(type_name: &str) -> Option<String> {
    let json = hashable_json(type_name)?;
    let digest = Sha256::digest(json.as_bytes());
    Some(format!(
        "RIHS01_{}",
        digest
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect::<String>()
    ))
}

/// The type-hash chunk of an rmw_zenoh key for `distro`.
pub fn type_hash(type_name: &str, distro: Distro) -> Option<String> {
    match distro {
        Distro::Humble => fields_of(type_name).map(|_| "TypeHashNotSupported".to_string()),
        Distro::Jazzy => rihs01(type_name),
    }
}

/// The DDS type name of `pkg/msg/Name`: `pkg::msg::dds_::Name_`.
pub fn dds_type_name(type_name: &str) -> Option<String> {
    let mut parts = type_name.split('/');
    match (parts.next(), parts.next(), parts.next(), parts.next()) {
        (Some(pkg), Some(kind), Some(name), None) if !pkg.is_empty() && !name.is_empty() => {
            Some(format!("{pkg}::{kind}::dds_::{name}_"))
        }
        _ => None,
    }
}
