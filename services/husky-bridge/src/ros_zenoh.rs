//! The two ways ROS 2 rides on Zenoh, and the strings and bytes each needs:
//!
//! - **rmw_zenoh** (ROS 2's Zenoh middleware): a topic's key is
//!   `<domain>/<topic without the leading '/'>/<pkg::msg::dds_::Name_>/<type hash>`; every sample
//!   carries a 33-byte attachment (sequence number i64, source timestamp i64 in ns, the
//!   publisher's 16-byte GID with its length byte, as zenoh-ext serialises them); entities announce
//!   themselves with liveliness tokens under `@ros2_lv/...` (how `ros2 node list` and
//!   `ros2 topic list` find them).
//! - **zenoh-bridge-ros2dds** (a bridge in front of a DDS robot): the key is the topic without the
//!   leading '/' (behind an optional prefix), the payload the raw CDR, no attachment.

use crate::typehash::{dds_type_name, type_hash, Distro};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use thiserror::Error;

/// A name or payload that does not fit the convention.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum WireError {
    /// A topic or namespace that is not a ROS name.
    #[error("bad ROS name {0:?}: use letters, digits, '_' and '/' separators")]
    Name(String),
    /// A type the bridge has no hash for.
    #[error("no type description for {0:?}")]
    Type(String),
    /// An attachment that is not rmw_zenoh's.
    #[error("attachment of {0} bytes is not rmw_zenoh's 33 (seq, timestamp, GID)")]
    Attachment(usize),
}

/// Which convention the robot side speaks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Convention {
    /// rmw_zenoh (ROS 2 with `RMW_IMPLEMENTATION=rmw_zenoh_cpp`).
    RmwZenoh,
    /// zenoh-bridge-ros2dds in front of a DDS robot: `ros2dds` in a settings file, as on the
    /// command line (`ros2_dds`, the name the file once wanted, is still read).
    #[serde(rename = "ros2dds", alias = "ros2_dds")]
    Ros2Dds,
}

/// How topic names become keys.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Naming {
    /// The convention.
    pub convention: Convention,
    /// ROS distribution (the type-hash chunk).
    pub distro: Distro,
    /// ROS_DOMAIN_ID.
    pub domain: u32,
    /// Namespace relative topics live under, e.g. `/a200_0000`.
    pub namespace: String,
    /// zenoh-bridge-ros2dds only: a prefix before every key (its `namespace` option); empty for none.
    pub key_prefix: String,
}

fn check_ros_name(s: &str) -> Result<(), WireError> {
    let ok = s
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '/')
        && !s.contains("//");
    if ok {
        Ok(())
    } else {
        Err(WireError::Name(s.to_string()))
    }
}

/// `namespace` + `topic` as a fully qualified ROS name (`/a200_0000/cmd_vel`); a topic starting with
/// '/' is already absolute.
pub fn qualify(namespace: &str, topic: &str) -> Result<String, WireError> {
    check_ros_name(namespace)?;
    check_ros_name(topic)?;
    let topic = topic.trim_end_matches('/');
    if topic.is_empty() {
        return Err(WireError::Name(topic.to_string()));
    }
    let full = if topic.starts_with('/') {
        topic.to_string()
    } else {
        format!("{}/{}", namespace.trim_end_matches('/'), topic)
    };
    Ok(if full.starts_with('/') {
        full
    } else {
        format!("/{full}")
    })
}

/// A ROS name with '/' replaced by '%', as liveliness tokens carry names (`%` alone for `/` or "").
pub fn mangle(name: &str) -> String {
    if name.is_empty() || name == "/" {
        "%".to_string()
    } else {
        name.replace('/', "%")
    }
}

impl Naming {
    /// The key a message of `type_name` on `topic` is published on.
    pub fn topic_key(&self, topic: &str, type_name: &str) -> Result<String, WireError> {
        let fq = qualify(&self.namespace, topic)?;
        let bare = fq.trim_start_matches('/');
        match self.convention {
            Convention::RmwZenoh => {
                let dds = dds_type_name(type_name)
                    .ok_or_else(|| WireError::Type(type_name.to_string()))?;
                let hash = type_hash(type_name, self.distro)
                    .ok_or_else(|| WireError::Type(type_name.to_string()))?;
                Ok(format!("{}/{bare}/{dds}/{hash}", self.domain))
            }
            Convention::Ros2Dds => Ok(if self.key_prefix.is_empty() {
                bare.to_string()
            } else {
                format!("{}/{bare}", self.key_prefix.trim_matches('/'))
            }),
        }
    }

    /// The key to subscribe to `topic` with: in rmw_zenoh any type hash (Humble's and Jazzy's
    /// publishers alike).
    pub fn subscribe_key(&self, topic: &str, type_name: &str) -> Result<String, WireError> {
        let key = self.topic_key(topic, type_name)?;
        Ok(match self.convention {
            Convention::RmwZenoh => match key.rsplit_once('/') {
                Some((head, _)) => format!("{head}/*"),
                None => key,
            },
            Convention::Ros2Dds => key,
        })
    }
}

/// rmw_zenoh's per-sample attachment.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Attachment {
    /// Publisher's sequence number (from 1).
    pub sequence_number: i64,
    /// Source timestamp, Unix ns.
    pub source_timestamp: i64,
    /// Publisher GID.
    pub gid: [u8; 16],
}

impl Attachment {
    /// Bytes on the wire.
    pub const LEN: usize = 33;

    /// The 33 bytes: i64 LE, i64 LE, the GID's length (16, as a zenoh-ext varint) and the GID.
    pub fn encode(&self) -> [u8; Self::LEN] {
        let mut out = [0u8; Self::LEN];
        out[0..8].copy_from_slice(&self.sequence_number.to_le_bytes());
        out[8..16].copy_from_slice(&self.source_timestamp.to_le_bytes());
        out[16] = 16;
        out[17..33].copy_from_slice(&self.gid);
        out
    }

    /// Reads the 33 bytes.
    pub fn decode(bytes: &[u8]) -> Result<Self, WireError> {
        if bytes.len() != Self::LEN || bytes[16] != 16 {
            return Err(WireError::Attachment(bytes.len()));
        }
        let mut seq = [0u8; 8];
        seq.copy_from_slice(&bytes[0..8]);
        let mut ts = [0u8; 8];
        ts.copy_from_slice(&bytes[8..16]);
        let mut gid = [0u8; 16];
        gid.copy_from_slice(&bytes[17..33]);
        Ok(Attachment {
            sequence_number: i64::from_le_bytes(seq),
            source_timestamp: i64::from_le_bytes(ts),
            gid,
        })
    }
}

/// A publisher's GID: the first 16 bytes of SHA-256(session id, entity id).
pub fn gid(zid: &str, entity: u32) -> [u8; 16] {
    let d = Sha256::new()
        .chain_update(zid.as_bytes())
        .chain_update(entity.to_le_bytes())
        .finalize();
    let mut g = [0u8; 16];
    g.copy_from_slice(&d[..16]);
    g
}

/// Kinds of rmw_zenoh entities in liveliness tokens.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EntityKind {
    /// A node.
    Node,
    /// A publisher.
    Publisher,
    /// A subscription.
    Subscription,
}

impl EntityKind {
    fn code(self) -> &'static str {
        match self {
            EntityKind::Node => "NN",
            EntityKind::Publisher => "MP",
            EntityKind::Subscription => "MS",
        }
    }
}

/// QoS chunk of a liveliness token: reliable, volatile, keep-last 10 (the ROS default profile,
/// written as rmw_zenoh writes defaults: empty fields).
pub const DEFAULT_QOS: &str = "::,10:,:,:,,";

/// Who the bridge is in the ROS graph.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeIdentity {
    /// ROS_DOMAIN_ID.
    pub domain: u32,
    /// The Zenoh session id.
    pub zid: String,
    /// Node id within the session.
    pub node_id: u32,
    /// Node namespace.
    pub namespace: String,
    /// Node name.
    pub name: String,
}

impl NodeIdentity {
    /// `@ros2_lv/<domain>/<zid>/<nid>/<nid>/NN/%/<namespace>/<name>`
    pub fn node_token(&self) -> String {
        format!(
            "@ros2_lv/{}/{}/{}/{}/{}/%/{}/{}",
            self.domain,
            self.zid,
            self.node_id,
            self.node_id,
            EntityKind::Node.code(),
            mangle(&self.namespace),
            self.name
        )
    }

    /// `@ros2_lv/<domain>/<zid>/<nid>/<eid>/MP|MS/%/<namespace>/<name>/<topic>/<type>/<hash>/<qos>`
    pub fn entity_token(
        &self,
        kind: EntityKind,
        entity_id: u32,
        fq_topic: &str,
        type_name: &str,
        distro: Distro,
    ) -> Result<String, WireError> {
        let dds = dds_type_name(type_name).ok_or_else(|| WireError::Type(type_name.to_string()))?;
        let hash =
            type_hash(type_name, distro).ok_or_else(|| WireError::Type(type_name.to_string()))?;
        Ok(format!(
            "@ros2_lv/{}/{}/{}/{}/{}/%/{}/{}/{}/{dds}/{hash}/{DEFAULT_QOS}",
            self.domain,
            self.zid,
            self.node_id,
            entity_id,
            kind.code(),
            mangle(&self.namespace),
            self.name,
            mangle(fq_topic)
        ))
    }
}
