//! The mocap service's settings (TOML): where the NatNet server is, how the mocap frame sits in the
//! world, which rigid bodies are the robot and the box, their filters, and the publishing rates.

use crate::frames::FrameMapping;
use crate::natnet::{self, Version};
use crate::tracker::FilterConfig;
use serde::{Deserialize, Serialize};
use std::net::Ipv4Addr;
use std::path::Path;
use thiserror::Error;

/// A settings file that cannot be used.
#[derive(Debug, Error)]
pub enum ConfigError {
    /// Unreadable file.
    #[error("cannot read {path}: {source}")]
    Io {
        /// File.
        path: String,
        /// Cause.
        source: std::io::Error,
    },
    /// Not valid TOML for these settings.
    #[error("{path}: {detail}")]
    Parse {
        /// File.
        path: String,
        /// What is wrong.
        detail: String,
    },
    /// A value out of range.
    #[error("invalid mocap settings: {0}")]
    Invalid(String),
}

/// Where the NatNet server is and how its data arrives.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NatNetConfig {
    /// Address of the machine running Motive.
    pub server: Ipv4Addr,
    /// The server's command port.
    pub command_port: u16,
    /// Data port (the server's multicast port, or the local port unicast data arrives on).
    pub data_port: u16,
    /// Multicast (Motive's default) or unicast.
    pub multicast: bool,
    /// Multicast group.
    pub multicast_group: Ipv4Addr,
    /// Local interface address (for the multicast membership and the sockets).
    pub local: Ipv4Addr,
    /// NatNet version assumed until the server's description says which it streams.
    pub version: String,
    /// Keep-alive period in unicast, s.
    pub keepalive_s: f64,
    /// How long to wait for the server's description before streaming blind, s.
    pub connect_timeout_s: f64,
}

impl Default for NatNetConfig {
    fn default() -> Self {
        NatNetConfig {
            server: Ipv4Addr::LOCALHOST,
            command_port: natnet::COMMAND_PORT,
            data_port: natnet::DATA_PORT,
            multicast: true,
            multicast_group: Ipv4Addr::from(natnet::MULTICAST_GROUP),
            local: Ipv4Addr::UNSPECIFIED,
            version: "4.1".into(),
            keepalive_s: 1.0,
            connect_timeout_s: 3.0,
        }
    }
}

/// Which rigid body is the robot or the box, and its filter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BodyConfig {
    /// Rigid-body name in Motive (matched through the model definitions).
    #[serde(default)]
    pub name: Option<String>,
    /// Streaming id (used when no name is given, or before the model definitions arrive).
    #[serde(default)]
    pub id: Option<i32>,
    /// Added to the body's heading, rad (markers not aligned with its x axis).
    #[serde(default)]
    pub yaw_offset: f64,
    /// Its filter.
    #[serde(default)]
    pub filter: Option<FilterConfig>,
}

impl BodyConfig {
    /// Whether a rigid body with `id` and `name` is this one.
    pub fn matches(&self, id: i32, name: Option<&str>) -> bool {
        match (&self.name, name) {
            (Some(want), Some(have)) => want == have,
            (Some(_), None) => self.id == Some(id),
            (None, _) => self.id == Some(id),
        }
    }
}

/// Publishing rates.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PublishConfig {
    /// Rate of `push/<robot>/state`, Hz (the controller's: 10); 0 = every frame.
    pub state_rate: f64,
    /// Publish robot + object at the mocap rate on `push/<robot>/mocap/state`.
    pub full_rate_state: bool,
    /// Publish every tracked body on `push/<robot>/mocap/bodies`.
    pub bodies: bool,
}

impl Default for PublishConfig {
    fn default() -> Self {
        PublishConfig {
            state_rate: 10.0,
            full_rate_state: true,
            bodies: true,
        }
    }
}

/// Everything the service needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MocapConfig {
    /// The NatNet server.
    pub natnet: NatNetConfig,
    /// Mocap frame → world.
    pub frames: FrameMapping,
    /// The robot's rigid body.
    pub robot: BodyConfig,
    /// The box's rigid body.
    pub object: BodyConfig,
    /// Filter of every other rigid body (and of robot and box unless they set their own).
    pub filter: FilterConfig,
    /// Publishing.
    pub publish: PublishConfig,
}

impl Default for MocapConfig {
    fn default() -> Self {
        MocapConfig {
            natnet: NatNetConfig::default(),
            frames: FrameMapping::default(),
            robot: BodyConfig {
                name: Some("husky".into()),
                id: Some(1),
                yaw_offset: 0.0,
                filter: None,
            },
            object: BodyConfig {
                name: Some("box".into()),
                id: Some(2),
                yaw_offset: 0.0,
                filter: None,
            },
            filter: FilterConfig::default(),
            publish: PublishConfig::default(),
        }
    }
}

impl MocapConfig {
    /// Reads and checks a TOML file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: p.clone(),
            source,
        })?;
        Self::parse(&text).map_err(|e| match e {
            ConfigError::Parse { detail, .. } => ConfigError::Parse { path: p, detail },
            other => other,
        })
    }

    /// Parses and checks TOML text.
    pub fn parse(text: &str) -> Result<Self, ConfigError> {
        let c: MocapConfig = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: "<text>".into(),
            detail: e.to_string(),
        })?;
        c.validate()?;
        Ok(c)
    }

    /// Checks ranges.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.filter.validate().map_err(ConfigError::Invalid)?;
        for (what, b) in [("robot", &self.robot), ("object", &self.object)] {
            if b.name.is_none() && b.id.is_none() {
                return Err(ConfigError::Invalid(format!(
                    "{what}: give a rigid-body name or id"
                )));
            }
            if let Some(f) = &b.filter {
                f.validate()
                    .map_err(|e| ConfigError::Invalid(format!("{what}: {e}")))?;
            }
            if !b.yaw_offset.is_finite() {
                return Err(ConfigError::Invalid(format!(
                    "{what}.yaw_offset is not finite"
                )));
            }
        }
        if !(self.publish.state_rate.is_finite() && self.publish.state_rate >= 0.0) {
            return Err(ConfigError::Invalid(
                "publish.state_rate must be ≥ 0".into(),
            ));
        }
        if !(self.frames.yaw.is_finite() && self.frames.origin.iter().all(|v| v.is_finite())) {
            return Err(ConfigError::Invalid(
                "frames: origin and yaw must be finite".into(),
            ));
        }
        if !(self.natnet.keepalive_s > 0.0 && self.natnet.connect_timeout_s >= 0.0) {
            return Err(ConfigError::Invalid(
                "natnet: keepalive_s must be > 0 and connect_timeout_s ≥ 0".into(),
            ));
        }
        self.version()?;
        Ok(())
    }

    /// The NatNet version assumed at start.
    pub fn version(&self) -> Result<Version, ConfigError> {
        self.natnet.version.parse().map_err(ConfigError::Invalid)
    }

    /// The filter of the robot: its own, or the common one with the non-holonomic constraint.
    pub fn robot_filter(&self) -> FilterConfig {
        self.robot.filter.unwrap_or(FilterConfig {
            lateral_speed_sigma: FilterConfig::robot().lateral_speed_sigma,
            ..self.filter
        })
    }

    /// The filter of the box.
    pub fn object_filter(&self) -> FilterConfig {
        self.object.filter.unwrap_or(self.filter)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_parse_and_bad_values_are_named() {
        let c = MocapConfig::parse("").expect("defaults");
        assert_eq!(c, MocapConfig::default());
        let c = MocapConfig::parse("[natnet]\nmulticast = false\nversion = \"3.1\"\n[robot]\nid = 4\n[frames]\nup_axis = \"z\"\n").expect("parses");
        assert!(!c.natnet.multicast && c.robot.id == Some(4) && c.robot.name.is_none());
        for bad in [
            "[natnet]\nversion = \"2.9\"\n",
            "[filter]\nyaw_sigma = -1.0\n",
            "[robot]\n",
            "[nat]\n",
            "[publish]\nstate_rate = -1.0\n",
        ] {
            assert!(MocapConfig::parse(bad).is_err(), "{bad}");
        }
    }
}
