//! From the mocap frame to the project's world frame (z up, x forward, REP-103), and from a
//! rigid body's 3-D pose to the planar pose [x, y, θ] the filter measures.
//!
//! OptiTrack streams y-up by default: a right-handed frame with y vertical. The world is z-up. The
//! mapping is the rotation R_x(+90°): (x, y, z)_mocap → (x, −z, y)_world. A rigid body's orientation
//! q maps body axes to mocap axes, and a body created in Motive has its axes aligned with the mocap
//! frame (so its own "up" is y as well); its world orientation is therefore R q R⁻¹, whose yaw about
//! the world z axis is the body's heading. On top come the placement of the mocap origin in the
//! world (translation and yaw) and a per-body yaw offset (markers not aligned with the body's x axis).

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use push_models::{wrap_angle, Pose2};
use serde::{Deserialize, Serialize};

/// Which mocap axis points up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum UpAxis {
    /// Motive's default.
    #[default]
    Y,
    /// Motive set to z-up (or a source that is already z-up, like ROS).
    Z,
}

/// Placement of the mocap frame in the world.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FrameMapping {
    /// The mocap frame's up axis.
    pub up_axis: UpAxis,
    /// World position of the mocap origin, m.
    pub origin: [f64; 2],
    /// World yaw of the mocap's (levelled) x axis, rad.
    pub yaw: f64,
}

impl Default for FrameMapping {
    fn default() -> Self {
        FrameMapping {
            up_axis: UpAxis::Y,
            origin: [0.0, 0.0],
            yaw: 0.0,
        }
    }
}

/// The rotation from the mocap frame to a z-up frame.
fn levelling(up: UpAxis) -> UnitQuaternion<f64> {
    match up {
        UpAxis::Y => {
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2)
        }
        UpAxis::Z => UnitQuaternion::identity(),
    }
}

impl FrameMapping {
    /// A mocap position in the z-up world frame (3-D).
    pub fn position_to_world(&self, p: [f64; 3]) -> Vector3<f64> {
        let level = levelling(self.up_axis) * Vector3::new(p[0], p[1], p[2]);
        let floor = Pose2::new(self.origin[0], self.origin[1], self.yaw)
            .transform_point(nalgebra::Vector2::new(level.x, level.y));
        Vector3::new(floor.x, floor.y, level.z)
    }

    /// The planar world pose of a rigid body at position `p` with orientation `q` = (qx, qy, qz, qw)
    /// in the mocap frame; `None` for a quaternion that is not a rotation (zero or non-finite).
    pub fn planar_pose(&self, p: [f64; 3], q: [f64; 4], yaw_offset: f64) -> Option<Pose2> {
        let raw = Quaternion::new(q[3], q[0], q[1], q[2]);
        let n = raw.norm();
        if !n.is_finite() || n < 1e-6 || p.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let level = levelling(self.up_axis);
        let world = level * UnitQuaternion::from_quaternion(raw) * level.inverse();
        let pos = self.position_to_world(p);
        Some(Pose2::new(
            pos.x,
            pos.y,
            wrap_angle(yaw_of(&world) + self.yaw + yaw_offset),
        ))
    }
}

/// Heading about z of a rotation: the angle of its rotated x axis projected on the floor (well
/// defined unless the body points straight up).
pub fn yaw_of(q: &UnitQuaternion<f64>) -> f64 {
    let x = q * Vector3::x();
    x.y.atan2(x.x)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn y_up_quat_about_vertical(angle: f64) -> [f64; 4] {
        // A rotation about the mocap y axis (vertical when y is up).
        let q = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), angle);
        [q.i, q.j, q.k, q.w]
    }

    #[test]
    fn y_up_positions_map_to_z_up() {
        let m = FrameMapping::default();
        let w = m.position_to_world([1.0, 2.0, 3.0]);
        assert!((w - Vector3::new(1.0, -3.0, 2.0)).norm() < 1e-12, "{w}");
    }

    #[test]
    fn rotation_about_the_vertical_is_the_heading() {
        let m = FrameMapping::default();
        // +angle about y_mocap (up) maps to +angle about z_world? R_x(90) maps y to z, so a rotation
        // about +y becomes one about +z: the heading.
        for a in [-3.0, -1.0, 0.0, 0.5, 2.5] {
            let p = m
                .planar_pose([0.0, 0.0, 0.0], y_up_quat_about_vertical(a), 0.0)
                .expect("rotation");
            assert!(wrap_angle(p.theta - a).abs() < 1e-9, "{a} -> {}", p.theta);
        }
        // A body at mocap (1, 0.3, -2) is at world (1, 2), heading 0.
        let p = m
            .planar_pose([1.0, 0.3, -2.0], [0.0, 0.0, 0.0, 1.0], 0.0)
            .expect("rotation");
        assert!((p.x - 1.0).abs() < 1e-12 && (p.y - 2.0).abs() < 1e-12 && p.theta.abs() < 1e-12);
    }

    #[test]
    fn origin_yaw_and_offsets_apply() {
        let m = FrameMapping {
            up_axis: UpAxis::Z,
            origin: [1.0, -1.0],
            yaw: std::f64::consts::FRAC_PI_2,
        };
        let p = m
            .planar_pose([1.0, 0.0, 0.5], [0.0, 0.0, 0.0, 1.0], 0.1)
            .expect("rotation");
        assert!(
            (p.x - 1.0).abs() < 1e-12 && (p.y - 0.0).abs() < 1e-12,
            "{p:?}"
        );
        assert!((p.theta - (std::f64::consts::FRAC_PI_2 + 0.1)).abs() < 1e-12);
        assert!(m.planar_pose([0.0; 3], [0.0; 4], 0.0).is_none());
        assert!(m
            .planar_pose([f64::NAN, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0], 0.0)
            .is_none());
    }
}
