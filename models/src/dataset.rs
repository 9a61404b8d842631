//! Pushing datasets: trajectories of (robot state, object state, command) every 0.1 s, the
//! preprocessing of Sec 3.3.2 (contact filter Eq 3.16–3.17, velocity outliers), the object-frame
//! features and targets (Eq 3.7, 3.9–3.12), and the split by trajectory.

use crate::frames::{
    object_delta_in_object_frame, object_velocity_in_object_frame_with, robot_in_object_frame_with,
    Heading, ObjectDelta,
};
use crate::types::{wrap_angle, ObjectState, RobotState, UnicycleCommand};
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

/// One sample: states and the command applied from this instant to the next sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Time, s.
    pub t: f64,
    /// Robot state.
    pub robot: RobotState,
    /// Object state.
    pub object: ObjectState,
    /// Command applied over the next interval.
    pub command: UnicycleCommand,
}

/// Consecutive samples of one push.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Trajectory {
    /// Identifier (episode number in the recording).
    pub id: u64,
    /// Samples at a fixed period.
    pub samples: Vec<Sample>,
}

/// Contact filter of Eq 3.16–3.17.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ContactFilter {
    /// L_husky, m.
    pub robot_length: f64,
    /// W_box (depth along the push direction), m.
    pub object_width: f64,
    /// W_bumper, m: the chord the bumper's arc covers.
    pub bumper_width: f64,
    /// Slack ε, m.
    pub epsilon: f64,
}

impl Default for ContactFilter {
    /// The default world's robot and box, ε = 0.05 m.
    fn default() -> Self {
        ContactFilter::for_geometry(&crate::world::PushGeometry::default(), 0.05)
    }
}

impl ContactFilter {
    /// The filter for a robot and box of this geometry, with slack `epsilon`: W_bumper is the
    /// chord the bumper's ±half-angle arc of radius L/2 covers (2 · 0.495 · sin 35° ≈ 0.568 m for
    /// the Husky).
    pub fn for_geometry(geometry: &crate::world::PushGeometry, epsilon: f64) -> Self {
        let radius = geometry.robot_length / 2.0;
        ContactFilter {
            robot_length: geometry.robot_length,
            object_width: geometry.object_size[0],
            bumper_width: 2.0 * radius * geometry.bumper_half_angle_deg.to_radians().sin(),
            epsilon,
        }
    }

    /// Eq 3.16 (d_ro < L_husky/2 + W_box/2 + ε) and Eq 3.17 (|ᴿy_o| < W_bumper/2 + ε).
    pub fn in_contact(&self, robot: &RobotState, object: &ObjectState) -> bool {
        let d = robot.pose.distance(&object.pose);
        let rel = robot.pose.inverse_transform_point(object.pose.position());
        d < self.robot_length / 2.0 + self.object_width / 2.0 + self.epsilon
            && rel.y.abs() < self.bumper_width / 2.0 + self.epsilon
    }
}

/// Velocity outlier thresholds (the thesis removed estimator spikes of up to 20 rad/s).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct VelocityFilter {
    /// Largest plausible linear speed of robot or object, m/s.
    pub max_linear: f64,
    /// Largest plausible yaw rate of robot or object, rad/s.
    pub max_angular: f64,
}

impl Default for VelocityFilter {
    fn default() -> Self {
        VelocityFilter {
            max_linear: 1.0,
            max_angular: 2.0,
        }
    }
}

impl VelocityFilter {
    /// Whether the sample's velocities are plausible.
    pub fn plausible(&self, s: &Sample) -> bool {
        let vo = Vector2::new(s.object.vx, s.object.vy).norm();
        s.robot.v.abs() <= self.max_linear
            && vo <= self.max_linear
            && s.robot.omega.abs() <= self.max_angular
            && s.object.omega.abs() <= self.max_angular
    }
}

/// How many samples preprocessing dropped, and why.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct FilterReport {
    /// Samples in.
    pub samples_in: usize,
    /// Dropped: out of contact (Eq 3.16–3.17).
    pub out_of_contact: usize,
    /// Dropped: velocity outliers.
    pub velocity_outliers: usize,
    /// Samples kept.
    pub kept: usize,
    /// Contiguous segments the kept samples form.
    pub segments: usize,
}

/// Drops samples out of contact and velocity outliers; what remains is split into contiguous
/// segments (a dropped sample breaks a trajectory, so no transition spans a gap).
pub fn preprocess(
    trajectories: &[Trajectory],
    contact: &ContactFilter,
    velocity: &VelocityFilter,
) -> (Vec<Trajectory>, FilterReport) {
    let mut report = FilterReport::default();
    let mut out = Vec::new();
    for traj in trajectories {
        let mut current = Trajectory {
            id: traj.id,
            samples: Vec::new(),
        };
        for s in &traj.samples {
            report.samples_in += 1;
            let keep = if !contact.in_contact(&s.robot, &s.object) {
                report.out_of_contact += 1;
                false
            } else if !velocity.plausible(s) {
                report.velocity_outliers += 1;
                false
            } else {
                true
            };
            if keep {
                current.samples.push(*s);
                report.kept += 1;
            } else if !current.samples.is_empty() {
                out.push(std::mem::replace(
                    &mut current,
                    Trajectory {
                        id: traj.id,
                        samples: Vec::new(),
                    },
                ));
            }
        }
        if !current.samples.is_empty() {
            out.push(current);
        }
    }
    out.retain(|t| t.samples.len() >= 2);
    report.segments = out.len();
    (out, report)
}

/// Number of network inputs: robot in the object frame (x, y, sin θ, cos θ, ẋ, ẏ, ω_r − ω_o),
/// object velocity in its frame (ẋ, ẏ, ω), command in the object frame (v cos, v sin, ω).
pub const INPUT_DIM: usize = 13;
/// Number of network outputs: the object-frame state difference (Eq 3.7).
pub const OUTPUT_DIM: usize = 6;

/// Network input s_t in the object frame (Eq 3.9–3.12, with the velocity command as action).
pub fn input_features(
    robot: &RobotState,
    object: &ObjectState,
    command: &UnicycleCommand,
) -> [f32; INPUT_DIM] {
    input_features_with(
        robot,
        object,
        command,
        Heading::of(robot.pose.theta),
        Heading::of(object.pose.theta),
    )
}

/// [`input_features`] with the robot's and the object's headings already at hand (the rollout
/// computes each once per step and shares it with the world update); the same values to the bit.
/// The relative heading's sine and cosine come from the two headings' (the angle-difference
/// identities, within 2e-16 of the functions of the wrapped difference).
pub fn input_features_with(
    robot: &RobotState,
    object: &ObjectState,
    command: &UnicycleCommand,
    robot_heading: Heading,
    object_heading: Heading,
) -> [f32; INPUT_DIM] {
    let r = robot_in_object_frame_with(robot, object, robot_heading, object_heading);
    // sin and cos of r.theta, the wrapped θ_r − θ_o, from the two headings.
    let relative = robot_heading.minus(object_heading);
    let (ovx, ovy, oomega) = object_velocity_in_object_frame_with(object, object_heading);
    let cmd = object_heading.world_to_frame(Vector2::new(
        command.v * robot_heading.cos,
        command.v * robot_heading.sin,
    ));
    [
        r.x as f32,
        r.y as f32,
        relative.sin as f32,
        relative.cos as f32,
        r.vx as f32,
        r.vy as f32,
        r.omega as f32,
        ovx as f32,
        ovy as f32,
        oomega as f32,
        cmd.x as f32,
        cmd.y as f32,
        command.omega as f32,
    ]
}

/// Network target: ᴼΔx_o,t+1 (Eq 3.7 in the object frame; inverse of Eq 3.14).
pub fn target_delta(from: &ObjectState, to: &ObjectState) -> [f32; OUTPUT_DIM] {
    let d = object_delta_in_object_frame(from, to);
    [
        d.dx as f32,
        d.dy as f32,
        d.dtheta as f32,
        d.dvx as f32,
        d.dvy as f32,
        d.domega as f32,
    ]
}

/// Output vector as a state difference.
pub fn delta_from_output(o: &[f32]) -> ObjectDelta {
    let g = |i: usize| o.get(i).copied().unwrap_or(0.0) as f64;
    ObjectDelta {
        dx: g(0),
        dy: g(1),
        dtheta: g(2),
        dvx: g(3),
        dvy: g(4),
        domega: g(5),
    }
}

/// Inputs and targets of every transition of the given trajectories.
pub fn transitions(trajectories: &[Trajectory]) -> (Vec<[f32; INPUT_DIM]>, Vec<[f32; OUTPUT_DIM]>) {
    let mut x = Vec::new();
    let mut y = Vec::new();
    for t in trajectories {
        for w in t.samples.windows(2) {
            x.push(input_features(&w[0].robot, &w[0].object, &w[0].command));
            y.push(target_delta(&w[0].object, &w[1].object));
        }
    }
    (x, y)
}

/// Train/validation/test split by trajectory (no leakage), fractions of trajectories, seeded.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Split {
    /// Training trajectories.
    pub train: Vec<Trajectory>,
    /// Validation trajectories (early stopping).
    pub validation: Vec<Trajectory>,
    /// Test trajectories (reported figures).
    pub test: Vec<Trajectory>,
}

/// Cuts every trajectory into consecutive pieces of at most `steps` samples, each with its own id
/// (ids renumbered from 0), so a recording of a few long pushes (a lab session, the logger's
/// recording of a demo) still splits into train, validation and test by piece. Pieces shorter
/// than two samples carry no transition and are dropped.
pub fn chunk_trajectories(trajectories: &[Trajectory], steps: usize) -> Vec<Trajectory> {
    let steps = steps.max(2);
    let mut out = Vec::new();
    for t in trajectories {
        for piece in t.samples.chunks(steps) {
            if piece.len() >= 2 {
                out.push(Trajectory {
                    id: out.len() as u64,
                    samples: piece.to_vec(),
                });
            }
        }
    }
    out
}

/// Splits by trajectory id: every segment of one recorded trajectory lands in the same split.
pub fn split_by_trajectory(
    trajectories: Vec<Trajectory>,
    train: f64,
    validation: f64,
    seed: u64,
) -> Split {
    let mut ids: Vec<u64> = trajectories.iter().map(|t| t.id).collect();
    ids.sort_unstable();
    ids.dedup();
    // Seeded Fisher–Yates with a SplitMix64 stream (no RNG dependency in this crate).
    let mut state = seed ^ 0x9e37_79b9_7f4a_7c15;
    let mut next = || {
        state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    };
    for i in (1..ids.len()).rev() {
        let j = (next() % (i as u64 + 1)) as usize;
        ids.swap(i, j);
    }
    let n = ids.len();
    let n_train = ((n as f64) * train).round() as usize;
    let n_val = ((n as f64) * validation).round() as usize;
    let which = |id: u64| -> usize {
        let pos = ids.iter().position(|&x| x == id).unwrap_or(0);
        if pos < n_train {
            0
        } else if pos < n_train + n_val {
            1
        } else {
            2
        }
    };
    let mut split = Split::default();
    for t in trajectories {
        match which(t.id) {
            0 => split.train.push(t),
            1 => split.validation.push(t),
            _ => split.test.push(t),
        }
    }
    split
}

/// Angle difference helper for error metrics.
pub fn angle_error(a: f64, b: f64) -> f64 {
    wrap_angle(a - b).abs()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::Pose2;

    fn traj(id: u64, n: usize) -> Trajectory {
        let samples = (0..n)
            .map(|k| {
                let x = k as f64 * 0.03;
                Sample {
                    t: k as f64 * 0.1,
                    robot: RobotState {
                        pose: Pose2::new(x - 0.655, 0.0, 0.0),
                        v: 0.3,
                        omega: 0.0,
                    },
                    object: ObjectState {
                        pose: Pose2::new(x, 0.0, 0.0),
                        vx: 0.3,
                        vy: 0.0,
                        omega: 0.0,
                    },
                    command: UnicycleCommand::new(0.3, 0.0),
                }
            })
            .collect();
        Trajectory { id, samples }
    }

    #[test]
    fn contact_filter_follows_eq_3_16_and_3_17() {
        let f = ContactFilter::default();
        let o = ObjectState::at_rest(Pose2::new(0.0, 0.0, 0.0));
        assert!(f.in_contact(&RobotState::at_rest(Pose2::new(-0.655, 0.0, 0.0)), &o));
        assert!(
            !f.in_contact(&RobotState::at_rest(Pose2::new(-0.9, 0.0, 0.0)), &o),
            "too far"
        );
        assert!(
            !f.in_contact(&RobotState::at_rest(Pose2::new(0.0, -0.6, 0.0)), &o),
            "beside the bumper"
        );
    }

    #[test]
    fn preprocessing_drops_and_splits() {
        let mut t = traj(1, 10);
        t.samples[4].robot.pose.x -= 1.0; // out of contact
        t.samples[7].object.omega = 20.0; // estimator spike
        let (segments, report) =
            preprocess(&[t], &ContactFilter::default(), &VelocityFilter::default());
        assert_eq!(
            (report.out_of_contact, report.velocity_outliers, report.kept),
            (1, 1, 8)
        );
        let lens: Vec<_> = segments.iter().map(|s| s.samples.len()).collect();
        assert_eq!(lens, vec![4, 2, 2]);
    }

    #[test]
    fn split_has_no_leakage() {
        let trajs: Vec<_> = (0..50).flat_map(|i| vec![traj(i, 5), traj(i, 3)]).collect();
        let s = split_by_trajectory(trajs, 0.7, 0.1, 3);
        let ids = |v: &[Trajectory]| {
            v.iter()
                .map(|t| t.id)
                .collect::<std::collections::BTreeSet<_>>()
        };
        let (a, b, c) = (ids(&s.train), ids(&s.validation), ids(&s.test));
        assert_eq!((a.len(), b.len(), c.len()), (35, 5, 10));
        assert!(a.is_disjoint(&b) && a.is_disjoint(&c) && b.is_disjoint(&c));
    }

    #[test]
    fn features_of_a_straight_push() {
        let t = traj(0, 2);
        let x = input_features(
            &t.samples[0].robot,
            &t.samples[0].object,
            &t.samples[0].command,
        );
        assert!((x[0] + 0.655).abs() < 1e-6 && x[1].abs() < 1e-6 && (x[3] - 1.0).abs() < 1e-6);
        assert!((x[10] - 0.3).abs() < 1e-6 && x[11].abs() < 1e-6);
        let y = target_delta(&t.samples[0].object, &t.samples[1].object);
        assert!((y[0] - 0.03).abs() < 1e-6 && y[1].abs() < 1e-6);
    }

    #[test]
    fn chunks_keep_every_sample_in_order_with_new_ids() {
        let t = vec![traj(7, 45), traj(9, 21)];
        let pieces = chunk_trajectories(&t, 20);
        // 45 -> 20 + 20 + 5; 21 -> 20 + one sample, which carries no transition and is dropped.
        assert_eq!(
            pieces.iter().map(|p| p.samples.len()).collect::<Vec<_>>(),
            vec![20, 20, 5, 20]
        );
        assert_eq!(
            pieces.iter().map(|p| p.id).collect::<Vec<_>>(),
            vec![0, 1, 2, 3]
        );
        assert_eq!(pieces[1].samples[0], t[0].samples[20]);
    }
}
