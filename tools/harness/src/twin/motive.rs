//! The OptiTrack Motive stand-in's core, without I/O: the world's true poses in, NatNet frames
//! of the rigid bodies `husky` and `box` out, in Motive's y-up frame, with the imperfections of
//! [`MotiveConfig`]: noise, lost frames, occluded spans, the stream stopping, the camera latency
//! and Motive's own clock in the timestamps. The driver ([`super::service`]) sends each frame
//! when its latency has passed.

use super::config::{Body, MotiveConfig};
use push_mocap::natnet::{
    Description, FrameOfData, ModelDef, RigidBody, RigidBodyDescription, Version,
};
use push_models::Pose2;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use rand_pcg::Pcg64;

/// Streaming id of the robot's rigid body.
pub const ROBOT_ID: i32 = 1;
/// Streaming id of the box's.
pub const OBJECT_ID: i32 = 2;
/// Ticks per second of the stand-in's high-resolution clock (Motive reports its own in the server
/// description; 10 MHz is what the NatNet SDK's samples show).
pub const CLOCK_HZ: u64 = 10_000_000;
/// Height of the robot's marker set's centroid above the floor, m (for the frames' y).
const ROBOT_HEIGHT: f64 = 0.35;

/// The model definitions Motive sends on request: the two rigid bodies.
pub fn model_def(object_name: &str) -> ModelDef {
    let rb = |name: &str, id| {
        Description::RigidBody(RigidBodyDescription {
            name: name.into(),
            id,
            parent_id: -1,
            ..RigidBodyDescription::default()
        })
    };
    ModelDef {
        descriptions: vec![rb("husky", ROBOT_ID), rb(object_name, OBJECT_ID)],
    }
}

/// A planar world pose as Motive streams it (y up, the inverse of the mocap service's
/// `FrameMapping` with its defaults): world (x, y) at height h is mocap (x, h, −y), and a heading
/// θ about world z is a rotation by θ about mocap y, quaternion (0, sin θ/2, 0, cos θ/2).
pub fn y_up_rigid_body(id: i32, pose: Pose2, height: f64, tracked: bool) -> RigidBody {
    let (s, c) = (pose.theta / 2.0).sin_cos();
    RigidBody {
        id,
        position: [pose.x as f32, height as f32, -pose.y as f32],
        orientation: [0.0, s as f32, 0.0, c as f32],
        mean_error: 0.0002,
        params: tracked as i16,
    }
}

/// One frame ready to go out: the frame and how long after the truth's instant it leaves.
#[derive(Debug, Clone, PartialEq)]
pub struct OutgoingFrame {
    /// The frame.
    pub frame: FrameOfData,
    /// Mid-exposure to transmit, s (the driver waits this long before sending).
    pub latency_s: f64,
}

/// A fault starting or ending at a frame, for the world's event stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultChange {
    /// A body stopped being tracked.
    Occluded(Body),
    /// It is tracked again.
    Tracked(Body),
    /// The stream stopped for good.
    StreamStopped,
}

impl FaultChange {
    /// The event's reason.
    pub fn reason(self) -> &'static str {
        match self {
            FaultChange::Occluded(Body::Robot) => "robot_occluded",
            FaultChange::Occluded(Body::Object) => "object_occluded",
            FaultChange::Tracked(Body::Robot) => "robot_tracked",
            FaultChange::Tracked(Body::Object) => "object_tracked",
            FaultChange::StreamStopped => "stream_stopped",
        }
    }
}

/// The stand-in's state between frames.
#[derive(Debug, Clone)]
pub struct MotiveStandIn {
    cfg: MotiveConfig,
    version: Version,
    object_height: f64,
    rng: Pcg64,
    frame_number: i32,
    /// The world's episode and its first frame's time: the faults' clock starts there.
    first_t: Option<(u64, f64)>,
    /// The stream's first frame's time: Motive's timestamps count from it, across episodes.
    stream_t0: Option<f64>,
    /// Whether the robot and the box were hidden at the last frame, and whether it had stopped.
    hidden_then: (bool, bool),
    stopped: bool,
    /// Fault changes since the driver last took them.
    changes: Vec<FaultChange>,
    /// Frames made, lost and sent so far.
    pub stats: MotiveStats,
}

/// What the stand-in did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct MotiveStats {
    /// Truth states turned into frames.
    pub frames: u64,
    /// Frames lost on purpose (the drop rate).
    pub dropped: u64,
    /// Frames with a body occluded.
    pub occluded: u64,
    /// Truth states after the stream stopped.
    pub after_stop: u64,
}

impl MotiveStandIn {
    /// A stand-in with these imperfections; `object_height` is the box's height, m (its
    /// markers' centroid is at half of it).
    pub fn new(cfg: MotiveConfig, object_height: f64) -> Self {
        let version = cfg.natnet_version.parse().unwrap_or(Version::V4_1);
        let rng = Pcg64::seed_from_u64(cfg.seed);
        MotiveStandIn {
            cfg,
            version,
            object_height,
            rng,
            frame_number: 0,
            first_t: None,
            stream_t0: None,
            hidden_then: (false, false),
            stopped: false,
            changes: Vec::new(),
            stats: MotiveStats::default(),
        }
    }

    /// The faults that started or ended since the last call, in order.
    pub fn take_changes(&mut self) -> Vec<FaultChange> {
        std::mem::take(&mut self.changes)
    }

    /// Notes a body's tracking turning on or off.
    fn note(&mut self, body: Body, hidden: bool, was: bool) {
        match (was, hidden) {
            (false, true) => self.changes.push(FaultChange::Occluded(body)),
            (true, false) => self.changes.push(FaultChange::Tracked(body)),
            _ => {}
        }
    }

    /// The NatNet version it streams.
    pub fn version(&self) -> Version {
        self.version
    }

    fn hidden(&self, body: Body, since_start: f64) -> bool {
        self.cfg.occlusions.iter().any(|o| {
            o.body == body && since_start >= o.start_s && since_start < o.start_s + o.duration_s
        })
    }

    fn noisy(&mut self, p: Pose2) -> Pose2 {
        let sp = self.cfg.position_sigma_m;
        let sy = self.cfg.yaw_sigma_deg.to_radians();
        let mut draw = |sigma: f64| {
            if sigma > 0.0 {
                Normal::new(0.0, sigma).map_or(0.0, |n| n.sample(&mut self.rng))
            } else {
                0.0
            }
        };
        Pose2::new(p.x + draw(sp), p.y + draw(sp), p.theta + draw(sy))
    }

    /// The frame of the world's poses at truth time `t` (s, the simulator's clock) of its
    /// `episode`, taken when the lab machine's clock read `host_s` (s): `None` when the frame is
    /// lost or the stream has stopped. The faults' times count from the episode's first frame (a
    /// reset starts them over). Frame numbers count every exposure, lost ones too, as Motive's do.
    pub fn frame(
        &mut self,
        t: f64,
        episode: u64,
        robot: Pose2,
        object: Pose2,
        host_s: f64,
    ) -> Option<OutgoingFrame> {
        let first = match self.first_t {
            Some((e, t0)) if e == episode => t0,
            _ => {
                self.first_t = Some((episode, t));
                self.stopped = false;
                t
            }
        };
        let since = t - first;
        let streaming = t - *self.stream_t0.get_or_insert(t);
        self.frame_number = self.frame_number.wrapping_add(1);
        if self.cfg.stop_after_s.is_some_and(|s| since >= s) {
            if !self.stopped {
                self.stopped = true;
                self.changes.push(FaultChange::StreamStopped);
            }
            self.stats.after_stop += 1;
            return None;
        }
        let hidden = (
            self.hidden(Body::Robot, since),
            self.hidden(Body::Object, since),
        );
        let was = self.hidden_then;
        self.note(Body::Robot, hidden.0, was.0);
        self.note(Body::Object, hidden.1, was.1);
        self.hidden_then = hidden;
        self.stats.frames += 1;
        if self.cfg.drop_rate > 0.0 && self.rng.random::<f64>() < self.cfg.drop_rate {
            self.stats.dropped += 1;
            return None;
        }
        let (robot_seen, object_seen) = (!hidden.0, !hidden.1);
        if !(robot_seen && object_seen) {
            self.stats.occluded += 1;
        }
        let (r, o) = (self.noisy(robot), self.noisy(object));
        let jitter = if self.cfg.latency_jitter_s > 0.0 {
            Normal::new(0.0, self.cfg.latency_jitter_s).map_or(0.0, |n| n.sample(&mut self.rng))
        } else {
            0.0
        };
        let latency_s = (self.cfg.latency_s + jitter).max(0.0);
        // Motive's clock: the lab machine's plus the offset, in ticks.
        let motive_s = host_s + self.cfg.clock_offset_s;
        let ticks = |s: f64| (s.max(0.0) * CLOCK_HZ as f64).round() as u64;
        let mid = ticks(motive_s);
        let frame = FrameOfData {
            frame_number: self.frame_number,
            rigid_bodies: vec![
                y_up_rigid_body(ROBOT_ID, r, ROBOT_HEIGHT, robot_seen),
                y_up_rigid_body(OBJECT_ID, o, self.object_height / 2.0, object_seen),
            ],
            // Seconds since streaming began, on Motive's clock: it runs on through the world's
            // resets (a timestamp that went back would make the client's filter step backwards).
            timestamp: streaming.max(0.0) + 1.0,
            stamp_camera_mid_exposure: mid,
            stamp_data_received: mid + ticks(latency_s * 0.5),
            stamp_transmit: mid + ticks(latency_s),
            ..FrameOfData::default()
        };
        Some(OutgoingFrame { frame, latency_s })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use push_mocap::frames::FrameMapping;

    fn quiet() -> MotiveConfig {
        MotiveConfig {
            position_sigma_m: 0.0,
            yaw_sigma_deg: 0.0,
            latency_jitter_s: 0.0,
            drop_rate: 0.0,
            ..MotiveConfig::default()
        }
    }

    #[test]
    fn the_mocap_service_reads_back_the_pose_it_was_given() {
        let m = FrameMapping::default();
        for pose in [
            Pose2::new(1.0, 2.0, 0.3),
            Pose2::new(-3.5, 0.25, -2.9),
            Pose2::new(0.0, -1.0, 3.1),
        ] {
            let rb = y_up_rigid_body(1, pose, 0.3, true);
            let back = m
                .planar_pose(
                    rb.position.map(f64::from),
                    rb.orientation.map(f64::from),
                    0.0,
                )
                .unwrap();
            assert!((back.x - pose.x).abs() < 1e-6 && (back.y - pose.y).abs() < 1e-6);
            assert!(push_models::wrap_angle(back.theta - pose.theta).abs() < 1e-6);
        }
    }

    #[test]
    fn timestamps_give_the_latency_on_motives_clock() {
        let mut s = MotiveStandIn::new(quiet(), 0.32);
        let f = s
            .frame(
                0.0,
                0,
                Pose2::new(0.0, 0.0, 0.0),
                Pose2::new(1.0, 0.0, 0.0),
                50.0,
            )
            .unwrap();
        let latency = f.frame.system_latency(CLOCK_HZ).unwrap();
        assert!((latency - 0.00556).abs() < 1e-6, "{latency}");
        assert_eq!(f.latency_s, 0.00556);
        // Motive's clock runs an hour ahead of the lab machine's.
        let mid = f.frame.stamp_camera_mid_exposure as f64 / CLOCK_HZ as f64;
        assert!((mid - 3650.0).abs() < 1e-6, "{mid}");
    }

    #[test]
    fn occluded_spans_clear_the_tracking_flag_and_the_stream_stops() {
        let cfg = MotiveConfig {
            occlusions: vec![super::super::config::Occlusion {
                body: Body::Object,
                start_s: 1.0,
                duration_s: 0.5,
            }],
            stop_after_s: Some(3.0),
            ..quiet()
        };
        let mut s = MotiveStandIn::new(cfg, 0.32);
        let p = Pose2::new(0.0, 0.0, 0.0);
        let tracked = |s: &mut MotiveStandIn, t: f64| {
            s.frame(t, 0, p, p, t).map(|f| {
                f.frame
                    .rigid_bodies
                    .iter()
                    .map(|b| b.tracking_valid())
                    .collect::<Vec<_>>()
            })
        };
        assert_eq!(tracked(&mut s, 0.0), Some(vec![true, true]));
        assert_eq!(tracked(&mut s, 1.2), Some(vec![true, false]));
        assert_eq!(tracked(&mut s, 1.6), Some(vec![true, true]));
        assert_eq!(tracked(&mut s, 3.0), None);
        // A new episode starts the faults' clock over; Motive's timestamps run on.
        let before = s.frame(3.5, 0, p, p, 3.5);
        assert!(before.is_none(), "stopped");
        let f = s.frame(4.0, 1, p, p, 4.0).unwrap();
        assert!(
            (f.frame.timestamp - 5.0).abs() < 1e-9,
            "{}",
            f.frame.timestamp
        );
        assert_eq!(s.stats.occluded, 1);
        assert_eq!(s.stats.after_stop, 2);
        assert_eq!(
            s.take_changes(),
            vec![
                FaultChange::Occluded(Body::Object),
                FaultChange::Tracked(Body::Object),
                FaultChange::StreamStopped
            ]
        );
    }

    #[test]
    fn frames_are_lost_at_the_drop_rate_and_numbers_go_on() {
        let cfg = MotiveConfig {
            drop_rate: 0.1,
            ..quiet()
        };
        let mut s = MotiveStandIn::new(cfg, 0.32);
        let p = Pose2::new(0.0, 0.0, 0.0);
        let mut last = 0;
        let mut gaps = 0;
        for i in 0..10_000 {
            if let Some(f) = s.frame(i as f64 / 120.0, 0, p, p, 0.0) {
                if f.frame.frame_number != last + 1 {
                    gaps += 1;
                }
                last = f.frame.frame_number;
            }
        }
        let rate = s.stats.dropped as f64 / s.stats.frames as f64;
        assert!((0.08..0.12).contains(&rate), "{rate}");
        assert!(gaps > 500, "{gaps}");
    }
}
