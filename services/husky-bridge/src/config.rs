//! The bridge's settings (TOML): the ROS side's convention, distribution, domain and namespace,
//! the Clearpath A200 topics, the safety limits, the controller it obeys.

use crate::ros_zenoh::{qualify, Convention, Naming};
use crate::safety::{Limits, Timing};
use crate::typehash::Distro;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Topics on the robot, relative to the namespace unless they start with '/'.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Topics {
    /// Velocity commands out.
    pub cmd_vel: String,
    /// Odometry in (`platform/odom` or `platform/odom/filtered`).
    pub odom: String,
    /// 2-D LiDAR in.
    pub scan: String,
    /// E-stop state in (std_msgs/Bool, true = stopped).
    pub estop: String,
}

impl Default for Topics {
    /// Clearpath A200 (Husky) topics.
    fn default() -> Self {
        Topics {
            cmd_vel: "cmd_vel".into(),
            odom: "platform/odom/filtered".into(),
            scan: "sensors/lidar2d_0/scan".into(),
            estop: "platform/emergency_stop".into(),
        }
    }
}

/// The message type on `cmd_vel`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CmdType {
    /// Twist on Humble, TwistStamped on Jazzy.
    Auto,
    /// geometry_msgs/msg/Twist.
    Twist,
    /// geometry_msgs/msg/TwistStamped.
    TwistStamped,
}

/// A ROS pose topic that feeds the mocap service's generic source.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseSource {
    /// geometry_msgs/msg/PoseStamped topic, e.g. `/vrpn_mocap/husky/pose`.
    pub topic: String,
    /// Rigid-body name it becomes (`[robot] name` / `[object] name` of the mocap settings).
    pub body: String,
}

/// Everything the bridge needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BridgeConfig {
    /// rmw_zenoh or zenoh-bridge-ros2dds.
    pub convention: Convention,
    /// ROS 2 distribution on the robot.
    pub distro: Distro,
    /// ROS_DOMAIN_ID.
    pub domain: u32,
    /// The robot's namespace.
    pub namespace: String,
    /// zenoh-bridge-ros2dds: a prefix before every key (empty: none).
    pub key_prefix: String,
    /// The bridge's node name in the ROS graph (rmw_zenoh).
    pub node_name: String,
    /// Topics.
    pub topics: Topics,
    /// Type on `cmd_vel`.
    pub cmd_type: CmdType,
    /// `frame_id` of TwistStamped commands.
    pub cmd_frame_id: String,
    /// The controller service whose commands are obeyed: the first session whose liveliness token
    /// `push/<robot>/alive/<controller>/<zid>` appears, and only its commands on
    /// `push/<robot>/cmd_vel` ([`crate::follow`]).
    pub controller: String,
    /// Velocity and acceleration bounds.
    pub limits: Limits,
    /// Rate, timeout, trailing zeros.
    pub timing: Timing,
    /// LiDAR pose on the robot (x, y, yaw), for the scans' sensor pose.
    pub lidar_mount: [f64; 3],
    /// Pose topics for the mocap service's generic source.
    pub poses: Vec<PoseSource>,
    /// Endpoints of the robot's Zenoh router for the ROS side (empty: the mesh session reaches it).
    pub ros_connect: Vec<String>,
}

impl Default for BridgeConfig {
    fn default() -> Self {
        BridgeConfig {
            convention: Convention::RmwZenoh,
            distro: Distro::Jazzy,
            domain: 0,
            namespace: "/a200_0000".into(),
            key_prefix: String::new(),
            node_name: "push_husky_bridge".into(),
            topics: Topics::default(),
            cmd_type: CmdType::Auto,
            cmd_frame_id: "base_link".into(),
            controller: "mppi".into(),
            limits: Limits::default(),
            timing: Timing::default(),
            lidar_mount: [0.0, 0.0, 0.0],
            poses: Vec::new(),
            ros_connect: Vec::new(),
        }
    }
}

impl BridgeConfig {
    /// Reads and checks a TOML file.
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        use anyhow::Context;
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let c: BridgeConfig =
            toml::from_str(&text).with_context(|| format!("bridge settings {}", path.display()))?;
        c.validate()?;
        Ok(c)
    }

    /// Checks names and numbers.
    pub fn validate(&self) -> anyhow::Result<()> {
        self.limits.validate().map_err(anyhow::Error::msg)?;
        let t = &self.timing;
        if !(t.rate_hz.is_finite()
            && t.rate_hz > 0.0
            && t.timeout_s.is_finite()
            && t.timeout_s > 0.0
            && t.tick_s >= 0.001
            && 2.0 * t.tick_s < t.timeout_s)
        {
            anyhow::bail!("timing: rate_hz and timeout_s must be positive, tick_s within [0.001, timeout_s / 2)");
        }
        for topic in [
            &self.topics.cmd_vel,
            &self.topics.odom,
            &self.topics.scan,
            &self.topics.estop,
        ]
        .into_iter()
        .chain(self.poses.iter().map(|p| &p.topic))
        {
            qualify(&self.namespace, topic)?;
        }
        push_proto::keys::check_name("controller", &self.controller)?;
        if self.node_name.is_empty()
            || !self
                .node_name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_')
        {
            anyhow::bail!("node_name {:?}: letters, digits and '_'", self.node_name);
        }
        if self.lidar_mount.iter().any(|v| !v.is_finite()) {
            anyhow::bail!("lidar_mount must be finite");
        }
        Ok(())
    }

    /// The key naming of the ROS side.
    pub fn naming(&self) -> Naming {
        Naming {
            convention: self.convention,
            distro: self.distro,
            domain: self.domain,
            namespace: self.namespace.clone(),
            key_prefix: self.key_prefix.clone(),
        }
    }

    /// Whether commands go out as TwistStamped.
    pub fn stamped_commands(&self) -> bool {
        match self.cmd_type {
            CmdType::Auto => self.distro == Distro::Jazzy,
            CmdType::Twist => false,
            CmdType::TwistStamped => true,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_settings_file_names_the_convention_as_the_flag_does() {
        for (text, expected) in [
            ("convention = \"ros2dds\"", Convention::Ros2Dds),
            ("convention = \"ros2_dds\"", Convention::Ros2Dds),
            ("convention = \"rmw_zenoh\"", Convention::RmwZenoh),
        ] {
            let c: BridgeConfig = toml::from_str(text).unwrap();
            assert_eq!(c.convention, expected, "{text}");
        }
        assert!(toml::from_str::<BridgeConfig>("convention = \"dds\"").is_err());
    }
}
