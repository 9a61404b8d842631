//! The view's core, without I/O: our messages in, Foxglove messages out.
//!
//! [`SceneBuilder`] turns what arrives on `push/<robot>/**` into the topics of one 3D scene in the
//! `world` frame (REP-103: x forward, z up): the robot's footprint and bumper arc, the box, the
//! goal, the obstacles of the world, the trails of both, the chosen MPPI trajectory and the
//! sampled ones coloured by cost, the corridor (path and circles) and its clearance grid, the LiDAR
//! scan, the mocap bodies and the episode events as logs. The live view ([`crate::service`]) and
//! `pushctl log scene` (recordings) run this same code, so a recording looks as the run did live.
//!
//! Nothing non-finite leaves it: a message with a non-finite pose or value is skipped and
//! counted ([`SceneStats::skipped`]).

use foxglove::messages::{
    self as fg, line_primitive, log, packed_element_field, ArrowPrimitive, Color, CubePrimitive,
    CylinderPrimitive, FrameTransform, FrameTransforms, LinePrimitive, PackedElementField, Point3,
    Pose, Quaternion, SceneEntity, SceneEntityDeletion, SceneUpdate, SpherePrimitive, Timestamp,
    Vector2, Vector3,
};
use foxglove::{Encode, Schema};
use push_models::world::{ObjectShape, WorldConfig};
use push_proto::keys::Stream;
use push_proto::msg;
use std::collections::VecDeque;

/// The fixed frame of every scene topic.
pub const WORLD_FRAME: &str = "world";

/// Height of the robot's body and of the LiDAR plane above the floor, m (display only).
const ROBOT_HEIGHT: f64 = 0.35;

/// Most corridor circles drawn (the path is subsampled evenly beyond that).
const MAX_CORRIDOR_CIRCLES: usize = 48;

/// Points on a drawn circle.
const CIRCLE_POINTS: usize = 32;

/// Settings of the scene.
#[derive(Debug, Clone)]
pub struct SceneConfig {
    /// Robot name: the topics are `/<robot>/...`.
    pub robot: String,
    /// Fewest nanoseconds between two scene updates of the robot and the box (the state arrives at
    /// 120 Hz; a 3D panel needs 30). The pass-through state is not decimated.
    pub state_period_ns: u64,
    /// Most positions a trail keeps (one per state update drawn).
    pub trail_points: usize,
}

impl SceneConfig {
    /// Defaults for `robot`: 30 Hz scene updates, 60 s of trail.
    pub fn for_robot(robot: &str) -> Self {
        SceneConfig {
            robot: robot.to_string(),
            state_period_ns: 33_333_333,
            trail_points: 1800,
        }
    }
}

/// One Foxglove message of the scene.
#[derive(Debug, Clone, PartialEq)]
pub enum ViewMessage {
    /// Entities of the 3D panel.
    Scene(SceneUpdate),
    /// `world` → robot and box frames.
    Transforms(FrameTransforms),
    /// The LiDAR scan.
    Scan(fg::LaserScan),
    /// The planner's clearance grid.
    Grid(fg::Grid),
    /// An episode event.
    Log(fg::Log),
    /// A velocity to plot (`/<robot>/cmd_vel`: commanded; `/<robot>/velocity`: measured), in
    /// our own `push.v1.VelocityCommand` schema.
    Velocity(msg::VelocityCommand),
}

impl ViewMessage {
    /// The Foxglove schema of the message (protobuf, with its FileDescriptorSet).
    pub fn schema(&self) -> Option<Schema> {
        match self {
            ViewMessage::Scene(_) => SceneUpdate::get_schema(),
            ViewMessage::Transforms(_) => FrameTransforms::get_schema(),
            ViewMessage::Scan(_) => fg::LaserScan::get_schema(),
            ViewMessage::Grid(_) => fg::Grid::get_schema(),
            ViewMessage::Log(_) => fg::Log::get_schema(),
            ViewMessage::Velocity(_) => Some(Schema::new(
                <msg::VelocityCommand as push_proto::descriptor::Named>::FULL_NAME,
                "protobuf",
                push_proto::descriptor::FILE_DESCRIPTOR_SET,
            )),
        }
    }

    /// The encoded message.
    pub fn encode(&self) -> Vec<u8> {
        use prost::Message;
        match self {
            ViewMessage::Scene(m) => m.encode_to_vec(),
            ViewMessage::Transforms(m) => m.encode_to_vec(),
            ViewMessage::Scan(m) => m.encode_to_vec(),
            ViewMessage::Grid(m) => m.encode_to_vec(),
            ViewMessage::Log(m) => m.encode_to_vec(),
            ViewMessage::Velocity(m) => m.encode_to_vec(),
        }
    }
}

/// A message for one topic, stamped.
#[derive(Debug, Clone, PartialEq)]
pub struct Output {
    /// The Foxglove topic (`/<robot>/scene/robot`, ...).
    pub topic: String,
    /// The time the content refers to, ns (the source message's header stamp).
    pub stamp_ns: u64,
    /// The message.
    pub message: ViewMessage,
}

/// What the builder has done.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SceneStats {
    /// Messages turned into scene topics.
    pub converted: u64,
    /// Robot-and-box updates left out by the scene rate (the state arrives faster).
    pub decimated: u64,
    /// Messages skipped because they carried a non-finite value or lacked a pose.
    pub skipped: u64,
}

/// Turns the robot's messages into scene topics. It keeps the trails and the goal between
/// messages; everything else is drawn from the message at hand.
pub struct SceneBuilder {
    cfg: SceneConfig,
    world: WorldConfig,
    last_state_ns: Option<u64>,
    episode: Option<u64>,
    robot_trail: VecDeque<[f64; 2]>,
    object_trail: VecDeque<[f64; 2]>,
    stats: SceneStats,
}

/// The colours of the scene, one place.
mod palette {
    use super::Color;
    pub const ROBOT: Color = rgba(0.95, 0.75, 0.10, 0.9);
    pub const BUMPER: Color = rgba(0.10, 0.10, 0.10, 1.0);
    pub const BOX: Color = rgba(0.55, 0.35, 0.17, 0.9);
    pub const GOAL: Color = rgba(0.10, 0.75, 0.20, 0.6);
    pub const OBSTACLE: Color = rgba(0.45, 0.45, 0.50, 0.9);
    pub const ROBOT_TRAIL: Color = rgba(0.95, 0.75, 0.10, 0.8);
    pub const OBJECT_TRAIL: Color = rgba(0.55, 0.35, 0.17, 0.8);
    pub const CHOSEN_ROBOT: Color = rgba(0.10, 0.35, 0.95, 1.0);
    pub const CHOSEN_OBJECT: Color = rgba(0.85, 0.10, 0.85, 1.0);
    pub const CORRIDOR_PATH: Color = rgba(0.0, 0.6, 0.6, 1.0);
    pub const CORRIDOR_CIRCLE: Color = rgba(0.0, 0.6, 0.6, 0.35);
    pub const MOCAP: Color = rgba(0.9, 0.2, 0.2, 0.9);
    pub const MOCAP_STALE: Color = rgba(0.5, 0.5, 0.5, 0.6);

    pub const fn rgba(r: f64, g: f64, b: f64, a: f64) -> Color {
        Color { r, g, b, a }
    }
}

/// Colour of a sampled trajectory whose cost sits at `t` in [0, 1] of the cycle's shown range:
/// green (cheapest) through yellow to red (dearest).
pub fn cost_color(t: f64) -> Color {
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        1.0
    };
    let (r, g) = if t < 0.5 {
        (2.0 * t, 1.0)
    } else {
        (1.0, 2.0 * (1.0 - t))
    };
    palette::rgba(r, g, 0.0, 0.55)
}

/// A header stamp as a Foxglove timestamp.
pub fn timestamp(ns: u64) -> Timestamp {
    let sec = (ns / 1_000_000_000).min(u32::MAX as u64) as u32;
    Timestamp::new(sec, (ns % 1_000_000_000) as u32)
}

/// A planar pose (x, y, heading θ about z) lifted to 3D at height `z`.
pub fn pose_3d(x: f64, y: f64, z: f64, theta: f64) -> Pose {
    Pose {
        position: Some(Vector3 { x, y, z }),
        orientation: Some(yaw(theta)),
    }
}

/// The rotation by `theta` about z.
pub fn yaw(theta: f64) -> Quaternion {
    let h = 0.5 * theta;
    Quaternion {
        x: 0.0,
        y: 0.0,
        z: h.sin(),
        w: h.cos(),
    }
}

/// A cylinder lying on its side on the floor, its axis along the object's y or x axis (heading
/// `theta`): the primitive's own axis (z) turned onto y by a quarter turn about x, or onto x by a
/// quarter turn about y, after the yaw.
pub fn lying_cylinder(
    x: f64,
    y: f64,
    theta: f64,
    object: &push_models::world::ObjectParams,
) -> CylinderPrimitive {
    use push_models::world::CylinderAxis;
    let (s, c) = (0.5 * theta).sin_cos();
    let q = std::f64::consts::FRAC_1_SQRT_2;
    let orientation = match object.axis {
        // yaw(θ) ⊗ (a quarter turn about x).
        CylinderAxis::Y => Quaternion {
            w: c * q,
            x: c * q,
            y: s * q,
            z: s * q,
        },
        // yaw(θ) ⊗ (a quarter turn about y).
        CylinderAxis::X => Quaternion {
            w: c * q,
            x: -s * q,
            y: c * q,
            z: s * q,
        },
    };
    let d = object.diameter();
    CylinderPrimitive {
        pose: Some(Pose {
            position: Some(Vector3 { x, y, z: d / 2.0 }),
            orientation: Some(orientation),
        }),
        size: Some(Vector3 {
            x: d,
            y: d,
            z: 2.0 * object.half_axis(),
        }),
        bottom_scale: 1.0,
        top_scale: 1.0,
        color: Some(palette::BOX),
    }
}

fn point(x: f64, y: f64, z: f64) -> Point3 {
    Point3 { x, y, z }
}

fn finite(values: &[f64]) -> bool {
    values.iter().all(|v| v.is_finite())
}

fn line(
    kind: line_primitive::Type,
    points: Vec<Point3>,
    thickness: f64,
    color: Color,
) -> LinePrimitive {
    LinePrimitive {
        r#type: kind as i32,
        pose: Some(pose_3d(0.0, 0.0, 0.0, 0.0)),
        thickness,
        scale_invariant: false,
        points,
        color: Some(color),
        colors: Vec::new(),
        indices: Vec::new(),
    }
}

/// Points of a circle of `radius` about (cx, cy), at height `z`.
fn circle(cx: f64, cy: f64, radius: f64, z: f64) -> Vec<Point3> {
    (0..CIRCLE_POINTS)
        .map(|i| {
            let a = std::f64::consts::TAU * i as f64 / CIRCLE_POINTS as f64;
            point(cx + radius * a.cos(), cy + radius * a.sin(), z)
        })
        .collect()
}

/// The bumper arc: the part of the circle of radius L_husky / 2 about the robot centre that
/// spans ±`half_angle` about the heading (Eq 4.14).
pub fn bumper_arc(x: f64, y: f64, theta: f64, radius: f64, half_angle: f64, z: f64) -> Vec<Point3> {
    const N: usize = 16;
    (0..=N)
        .map(|i| {
            let a = theta - half_angle + 2.0 * half_angle * i as f64 / N as f64;
            point(x + radius * a.cos(), y + radius * a.sin(), z)
        })
        .collect()
}

fn entity(id: &str, stamp_ns: u64) -> SceneEntity {
    SceneEntity {
        timestamp: Some(timestamp(stamp_ns)),
        frame_id: WORLD_FRAME.to_string(),
        id: id.to_string(),
        ..Default::default()
    }
}

fn scene(entities: Vec<SceneEntity>) -> ViewMessage {
    ViewMessage::Scene(SceneUpdate {
        deletions: Vec::new(),
        entities,
    })
}

fn stamp_of(h: &Option<msg::Header>) -> u64 {
    h.as_ref().map_or(0, |h| h.stamp_ns)
}

fn push_bounded(trail: &mut VecDeque<[f64; 2]>, p: [f64; 2], cap: usize) {
    if trail.len() >= cap {
        trail.pop_front();
    }
    trail.push_back(p);
}

impl SceneBuilder {
    /// A builder for the robot and the world of `cfg`.
    pub fn new(cfg: SceneConfig, world: WorldConfig) -> Self {
        SceneBuilder {
            cfg,
            world,
            last_state_ns: None,
            episode: None,
            robot_trail: VecDeque::new(),
            object_trail: VecDeque::new(),
            stats: SceneStats::default(),
        }
    }

    /// What it has done so far.
    pub fn stats(&self) -> SceneStats {
        self.stats
    }

    /// `/<robot>/<part>`.
    pub fn topic(&self, part: &str) -> String {
        format!("/{}/{part}", self.cfg.robot)
    }

    /// Every scene topic this builder writes, with its schema name (for a layout or a client
    /// that wants to know before the first message).
    pub fn topics(&self) -> Vec<(String, &'static str)> {
        [
            ("scene/robot", "foxglove.SceneUpdate"),
            ("scene/trail", "foxglove.SceneUpdate"),
            ("scene/world", "foxglove.SceneUpdate"),
            ("scene/goal", "foxglove.SceneUpdate"),
            ("scene/mppi", "foxglove.SceneUpdate"),
            ("scene/corridor", "foxglove.SceneUpdate"),
            ("scene/mocap", "foxglove.SceneUpdate"),
            ("tf", "foxglove.FrameTransforms"),
            ("scan", "foxglove.LaserScan"),
            ("clearance", "foxglove.Grid"),
            ("events", "foxglove.Log"),
            ("cmd_vel", "push.v1.VelocityCommand"),
            ("velocity", "push.v1.VelocityCommand"),
        ]
        .into_iter()
        .map(|(p, s)| (self.topic(p), s))
        .collect()
    }

    /// The static part of the scene: the world's obstacles (an empty update in a world without
    /// any, so that the topic exists).
    pub fn world_scene(&self, stamp_ns: u64) -> Output {
        let cubes = self
            .world
            .obstacles
            .iter()
            .map(|o| CubePrimitive {
                pose: Some(pose_3d(o.x, o.y, 0.25, o.theta)),
                size: Some(Vector3 {
                    x: o.size_x,
                    y: o.size_y,
                    z: 0.5,
                }),
                color: Some(palette::OBSTACLE),
            })
            .collect();
        let e = SceneEntity {
            cubes,
            ..entity("obstacles", stamp_ns)
        };
        Output {
            topic: self.topic("scene/world"),
            stamp_ns,
            message: scene(vec![e]),
        }
    }

    /// Converts one decoded, validated message of the robot's streams.
    pub fn convert(&mut self, item: &StreamMessage) -> Vec<Output> {
        let made = match item {
            StreamMessage::State(m) => self.state(m),
            StreamMessage::Diagnostics(m) => self.mppi(m),
            StreamMessage::Corridor(m) => self.corridor(m),
            StreamMessage::Goal(m) => self.goal(m),
            StreamMessage::Scan(m) => self.scan(m),
            StreamMessage::Mocap(m) => self.mocap(m),
            StreamMessage::Event(m) => Ok(self.event(m)),
            StreamMessage::Command(m) => Ok(vec![Output {
                topic: self.topic("cmd_vel"),
                stamp_ns: stamp_of(&m.header),
                message: ViewMessage::Velocity(m.clone()),
            }]),
        };
        match made {
            Ok(out) => {
                self.stats.converted += 1;
                out
            }
            Err(Skip::Decimated) => {
                self.stats.decimated += 1;
                Vec::new()
            }
            Err(Skip::Invalid) => {
                self.stats.skipped += 1;
                Vec::new()
            }
        }
    }

    /// The robot and the box (decimated to the scene rate), their trails and frames.
    fn state(&mut self, m: &msg::PushState) -> Result<Vec<Output>, Skip> {
        let stamp = stamp_of(&m.header);
        let (Some(r), Some(o)) = (m.robot.as_ref(), m.object.as_ref()) else {
            return Err(Skip::Invalid);
        };
        if !finite(&[r.x, r.y, r.theta, o.x, o.y, o.theta]) {
            return Err(Skip::Invalid);
        }
        if self.episode != Some(m.episode) {
            self.episode = Some(m.episode);
            self.robot_trail.clear();
            self.object_trail.clear();
            self.last_state_ns = None;
        }
        if let Some(last) = self.last_state_ns {
            // An eighth of a period of slack: 120 Hz stamps (8 333 333 ns apart) four apart
            // are 1 ns short of 30 Hz's period and must still count as one.
            let period = self.cfg.state_period_ns;
            if stamp >= last && stamp - last + period / 8 < period {
                return Err(Skip::Decimated);
            }
        }
        self.last_state_ns = Some(stamp);
        let cap = self.cfg.trail_points.max(2);
        push_bounded(&mut self.robot_trail, [r.x, r.y], cap);
        push_bounded(&mut self.object_trail, [o.x, o.y], cap);

        let robot = &self.world.robot;
        let object = &self.world.object;
        let bumper_radius = robot.bumper_radius();
        let half_angle = robot.bumper_half_angle_deg.to_radians();
        let robot_entity = SceneEntity {
            cubes: vec![CubePrimitive {
                pose: Some(pose_3d(r.x, r.y, ROBOT_HEIGHT / 2.0, r.theta)),
                size: Some(Vector3 {
                    x: robot.length,
                    y: robot.width,
                    z: ROBOT_HEIGHT,
                }),
                color: Some(palette::ROBOT),
            }]
            .into_iter()
            .chain((object.shape == ObjectShape::Box).then(|| CubePrimitive {
                pose: Some(pose_3d(o.x, o.y, object.height / 2.0, o.theta)),
                size: Some(Vector3 {
                    x: object.width,
                    y: object.length,
                    z: object.height,
                }),
                color: Some(palette::BOX),
            }))
            .collect(),
            cylinders: (object.shape == ObjectShape::Cylinder)
                .then(|| lying_cylinder(o.x, o.y, o.theta, object))
                .into_iter()
                .collect(),
            lines: vec![line(
                line_primitive::Type::LineStrip,
                bumper_arc(r.x, r.y, r.theta, bumper_radius, half_angle, ROBOT_HEIGHT),
                0.04,
                palette::BUMPER,
            )],
            arrows: vec![ArrowPrimitive {
                pose: Some(pose_3d(r.x, r.y, ROBOT_HEIGHT + 0.02, r.theta)),
                shaft_length: 0.4,
                shaft_diameter: 0.04,
                head_length: 0.12,
                head_diameter: 0.1,
                color: Some(palette::BUMPER),
            }],
            ..entity("robot_and_box", stamp)
        };
        let trail = |points: &VecDeque<[f64; 2]>, color| {
            line(
                line_primitive::Type::LineStrip,
                points.iter().map(|p| point(p[0], p[1], 0.01)).collect(),
                0.02,
                color,
            )
        };
        let trail_entity = SceneEntity {
            lines: vec![
                trail(&self.robot_trail, palette::ROBOT_TRAIL),
                trail(&self.object_trail, palette::OBJECT_TRAIL),
            ],
            ..entity("trails", stamp)
        };
        let transform = |child: String, x, y, theta| FrameTransform {
            timestamp: Some(timestamp(stamp)),
            parent_frame_id: WORLD_FRAME.to_string(),
            child_frame_id: child,
            translation: Some(Vector3 { x, y, z: 0.0 }),
            rotation: Some(yaw(theta)),
        };
        let robot_name = &self.cfg.robot;
        let measured = msg::VelocityCommand {
            header: m.header.clone(),
            v: r.v,
            omega: r.omega,
        };
        Ok(vec![
            Output {
                topic: self.topic("scene/robot"),
                stamp_ns: stamp,
                message: scene(vec![robot_entity]),
            },
            Output {
                topic: self.topic("scene/trail"),
                stamp_ns: stamp,
                message: scene(vec![trail_entity]),
            },
            Output {
                topic: self.topic("tf"),
                stamp_ns: stamp,
                message: ViewMessage::Transforms(FrameTransforms {
                    transforms: vec![
                        transform(format!("{robot_name}/base_link"), r.x, r.y, r.theta),
                        transform(format!("{robot_name}/box"), o.x, o.y, o.theta),
                    ],
                }),
            },
            Output {
                topic: self.topic("velocity"),
                stamp_ns: stamp,
                message: ViewMessage::Velocity(measured),
            },
        ])
    }

    /// The goal as a flat disc of its tolerance (0.1 m when it states none).
    fn goal(&mut self, m: &msg::Goal) -> Result<Vec<Output>, Skip> {
        if !finite(&[m.x, m.y, m.tolerance]) {
            return Err(Skip::Invalid);
        }
        let stamp = stamp_of(&m.header);
        let radius = if m.tolerance > 0.0 { m.tolerance } else { 0.1 };
        let e = SceneEntity {
            cylinders: vec![CylinderPrimitive {
                pose: Some(pose_3d(m.x, m.y, 0.005, 0.0)),
                size: Some(Vector3 {
                    x: 2.0 * radius,
                    y: 2.0 * radius,
                    z: 0.01,
                }),
                bottom_scale: 1.0,
                top_scale: 1.0,
                color: Some(palette::GOAL),
            }],
            spheres: vec![SpherePrimitive {
                pose: Some(pose_3d(m.x, m.y, 0.05, 0.0)),
                size: Some(Vector3 {
                    x: 0.06,
                    y: 0.06,
                    z: 0.06,
                }),
                color: Some(palette::GOAL),
            }],
            ..entity("goal", stamp)
        };
        Ok(vec![Output {
            topic: self.topic("scene/goal"),
            stamp_ns: stamp,
            message: scene(vec![e]),
        }])
    }

    /// The chosen trajectory (robot and box) and the shown samples, coloured by cost.
    fn mppi(&mut self, m: &msg::ControllerDiagnostics) -> Result<Vec<Output>, Skip> {
        let stamp = stamp_of(&m.header);
        let strip = |poses: &[msg::Pose2D], z| -> Option<Vec<Point3>> {
            poses
                .iter()
                .map(|p| finite(&[p.x, p.y]).then(|| point(p.x, p.y, z)))
                .collect()
        };
        let costs: Vec<f64> = m
            .samples
            .iter()
            .map(|s| s.cost)
            .filter(|c| c.is_finite())
            .collect();
        let lo = costs.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = costs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let span = if hi > lo { hi - lo } else { 1.0 };
        let mut lines = Vec::with_capacity(m.samples.len() + 2);
        for s in &m.samples {
            // A sample whose path is not finite is left out; the rest of the cycle still shows.
            if let Some(points) = strip(&s.robot, 0.03) {
                lines.push(line(
                    line_primitive::Type::LineStrip,
                    points,
                    0.01,
                    cost_color((s.cost - lo) / span),
                ));
            }
        }
        if let Some(chosen) = &m.chosen {
            let robot = strip(&chosen.robot, 0.05).ok_or(Skip::Invalid)?;
            let object = strip(&chosen.object, 0.05).ok_or(Skip::Invalid)?;
            lines.push(line(
                line_primitive::Type::LineStrip,
                robot,
                0.04,
                palette::CHOSEN_ROBOT,
            ));
            lines.push(line(
                line_primitive::Type::LineStrip,
                object,
                0.04,
                palette::CHOSEN_OBJECT,
            ));
        }
        let e = SceneEntity {
            lines,
            ..entity("mppi", stamp)
        };
        let mut out = vec![Output {
            topic: self.topic("scene/mppi"),
            stamp_ns: stamp,
            message: scene(vec![e]),
        }];
        // The goal the controller pushes to (it may have come from a flag, never on the mesh).
        if let Some(goal) = &m.goal {
            out.extend(self.goal(goal)?);
        }
        Ok(out)
    }

    /// The corridor's path and circles, and its clearance grid.
    fn corridor(&mut self, m: &msg::Corridor) -> Result<Vec<Output>, Skip> {
        let stamp = stamp_of(&m.header);
        let path: Vec<&msg::CorridorPoint> = m
            .path
            .iter()
            .filter(|p| finite(&[p.x, p.y, p.radius]) && p.radius >= 0.0)
            .collect();
        let mut lines = Vec::new();
        if !path.is_empty() {
            lines.push(line(
                line_primitive::Type::LineStrip,
                path.iter().map(|p| point(p.x, p.y, 0.02)).collect(),
                0.03,
                palette::CORRIDOR_PATH,
            ));
            let every = path.len().div_ceil(MAX_CORRIDOR_CIRCLES).max(1);
            for p in path.iter().step_by(every) {
                lines.push(line(
                    line_primitive::Type::LineLoop,
                    circle(p.x, p.y, p.radius, 0.015),
                    0.015,
                    palette::CORRIDOR_CIRCLE,
                ));
            }
        }
        let e = SceneEntity {
            lines,
            ..entity("corridor", stamp)
        };
        let mut out = vec![Output {
            topic: self.topic("scene/corridor"),
            stamp_ns: stamp,
            message: scene(vec![e]),
        }];
        if let Some(grid) = m
            .clearance
            .as_ref()
            .and_then(|g| float_grid(g, stamp, "clearance"))
        {
            out.push(Output {
                topic: self.topic("clearance"),
                stamp_ns: stamp,
                message: ViewMessage::Grid(grid),
            });
        }
        Ok(out)
    }

    /// The scan, in the world frame at the sensor's pose.
    fn scan(&mut self, m: &msg::LaserScan) -> Result<Vec<Output>, Skip> {
        let stamp = stamp_of(&m.header);
        let pose = m.sensor_pose.as_ref().ok_or(Skip::Invalid)?;
        let angles = [
            m.angle_min as f64,
            m.angle_max as f64,
            m.angle_increment as f64,
        ];
        if !finite(&[pose.x, pose.y, pose.theta]) || !finite(&angles) {
            return Err(Skip::Invalid);
        }
        let n = m.ranges.len();
        // Foxglove spaces the ranges evenly from start to end angle, inclusive.
        let end = m.angle_min as f64 + m.angle_increment as f64 * n.saturating_sub(1) as f64;
        // No return (a non-finite range) is 0: Foxglove draws nothing for it, as for a gap.
        let ranges: Vec<f64> = m
            .ranges
            .iter()
            .map(|&r| if r.is_finite() { r as f64 } else { 0.0 })
            .collect();
        Ok(vec![Output {
            topic: self.topic("scan"),
            stamp_ns: stamp,
            message: ViewMessage::Scan(fg::LaserScan {
                timestamp: Some(timestamp(stamp)),
                frame_id: WORLD_FRAME.to_string(),
                pose: Some(pose_3d(pose.x, pose.y, ROBOT_HEIGHT, pose.theta)),
                start_angle: m.angle_min as f64,
                end_angle: end,
                ranges,
                intensities: Vec::new(),
            }),
        }])
    }

    /// One sphere and heading arrow per tracked body (grey while it is not valid).
    fn mocap(&mut self, m: &msg::MocapFrame) -> Result<Vec<Output>, Skip> {
        let stamp = stamp_of(&m.header);
        let mut e = entity("mocap", stamp);
        for b in m.bodies.iter().filter(|b| finite(&[b.x, b.y, b.theta])) {
            let color = if b.valid {
                palette::MOCAP
            } else {
                palette::MOCAP_STALE
            };
            e.spheres.push(SpherePrimitive {
                pose: Some(pose_3d(b.x, b.y, 0.6, b.theta)),
                size: Some(Vector3 {
                    x: 0.08,
                    y: 0.08,
                    z: 0.08,
                }),
                color: Some(color),
            });
            e.arrows.push(ArrowPrimitive {
                pose: Some(pose_3d(b.x, b.y, 0.6, b.theta)),
                shaft_length: 0.25,
                shaft_diameter: 0.02,
                head_length: 0.08,
                head_diameter: 0.05,
                color: Some(color),
            });
        }
        Ok(vec![Output {
            topic: self.topic("scene/mocap"),
            stamp_ns: stamp,
            message: scene(vec![e]),
        }])
    }

    /// An episode event as a log line; a new episode also clears the MPPI and corridor drawings
    /// of the last one.
    fn event(&mut self, m: &msg::EpisodeEvent) -> Vec<Output> {
        let stamp = stamp_of(&m.header);
        let kind = msg::EventKind::try_from(m.kind).unwrap_or(msg::EventKind::Unspecified);
        let level = match kind {
            msg::EventKind::Collision | msg::EventKind::Refused => log::Level::Error,
            msg::EventKind::ContactLost
            | msg::EventKind::Timeout
            | msg::EventKind::CommandStale
            | msg::EventKind::Fault => log::Level::Warning,
            _ => log::Level::Info,
        };
        let text = event_text(m.episode, kind, &m.reason, &m.detail);
        let mut out = vec![Output {
            topic: self.topic("events"),
            stamp_ns: stamp,
            message: ViewMessage::Log(fg::Log {
                timestamp: Some(timestamp(stamp)),
                level: level as i32,
                message: text,
                name: self.cfg.robot.clone(),
                file: String::new(),
                line: 0,
            }),
        }];
        if kind == msg::EventKind::EpisodeStart {
            for part in ["scene/mppi", "scene/corridor"] {
                out.push(Output {
                    topic: self.topic(part),
                    stamp_ns: stamp,
                    message: ViewMessage::Scene(SceneUpdate {
                        deletions: vec![SceneEntityDeletion {
                            timestamp: Some(timestamp(stamp)),
                            r#type: fg::scene_entity_deletion::Type::All as i32,
                            id: String::new(),
                        }],
                        entities: Vec::new(),
                    }),
                });
            }
        }
        out
    }
}

/// Why a message gave no output.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Skip {
    /// Left out by the scene rate.
    Decimated,
    /// A non-finite value or a missing pose.
    Invalid,
}

/// Words for an event kind ("goal reached").
/// An event as one line: "episode N: <kind>: <detail>", the machine-readable reason in the
/// detail's place when there is no detail (said once: a detail already spells out its reason).
pub fn event_text(episode: u64, kind: msg::EventKind, reason: &str, detail: &str) -> String {
    let name = event_name(kind);
    let said = if detail.is_empty() { reason } else { detail };
    if said.is_empty() || said == name {
        format!("episode {episode}: {name}")
    } else {
        format!("episode {episode}: {name}: {said}")
    }
}

/// A kind of event in words.
pub fn event_name(kind: msg::EventKind) -> &'static str {
    match kind {
        msg::EventKind::Unspecified => "event",
        msg::EventKind::EpisodeStart => "episode start",
        msg::EventKind::ContactMade => "contact made",
        msg::EventKind::ContactLost => "contact lost",
        msg::EventKind::Collision => "collision",
        msg::EventKind::GoalReached => "goal reached",
        msg::EventKind::Timeout => "timeout",
        msg::EventKind::EpisodeEnd => "episode end",
        msg::EventKind::CommandStale => "command stale",
        msg::EventKind::Refused => "refused",
        msg::EventKind::Fault => "twin fault",
    }
}

/// A row-major float grid (x fastest) as a Foxglove grid of one float32 field `name`; `None` when
/// its size does not match its values or a value is not finite.
pub fn float_grid(g: &msg::FloatGrid, stamp_ns: u64, name: &str) -> Option<fg::Grid> {
    let (w, h) = (g.width as usize, g.height as usize);
    let origin = g.origin.as_ref()?;
    let ok = w > 0
        && h > 0
        && w.checked_mul(h) == Some(g.values.len())
        && g.resolution.is_finite()
        && g.resolution > 0.0
        && finite(&[origin.x, origin.y, origin.theta])
        && g.values.iter().all(|v| v.is_finite());
    if !ok {
        return None;
    }
    let mut data = Vec::with_capacity(4 * g.values.len());
    for v in &g.values {
        data.extend_from_slice(&v.to_le_bytes());
    }
    Some(fg::Grid {
        timestamp: Some(timestamp(stamp_ns)),
        frame_id: WORLD_FRAME.to_string(),
        pose: Some(pose_3d(origin.x, origin.y, 0.0, origin.theta)),
        column_count: g.width,
        cell_size: Some(Vector2 {
            x: g.resolution,
            y: g.resolution,
        }),
        row_stride: 4 * g.width,
        cell_stride: 4,
        fields: vec![PackedElementField {
            name: name.to_string(),
            offset: 0,
            r#type: packed_element_field::NumericType::Float32 as i32,
        }],
        data: data.into(),
    })
}

/// One decoded message of a robot stream the view draws.
#[derive(Debug, Clone)]
pub enum StreamMessage {
    /// `state` (or `mocap/state`).
    State(msg::PushState),
    /// `mppi/diag`.
    Diagnostics(msg::ControllerDiagnostics),
    /// `corridor`.
    Corridor(msg::Corridor),
    /// `goal`.
    Goal(msg::Goal),
    /// `scan`.
    Scan(msg::LaserScan),
    /// `mocap/bodies`.
    Mocap(msg::MocapFrame),
    /// `events`.
    Event(msg::EpisodeEvent),
    /// `cmd_vel`.
    Command(msg::VelocityCommand),
}

/// Decodes and validates a payload of `stream`. `Ok(None)`: the view does not draw that stream.
pub fn decode_stream(
    stream: Stream,
    payload: &[u8],
) -> Result<Option<StreamMessage>, push_proto::WireError> {
    use push_proto::decode_checked as d;
    Ok(Some(match stream {
        Stream::State => StreamMessage::State(d(payload)?),
        Stream::MppiDiag => StreamMessage::Diagnostics(d(payload)?),
        Stream::Corridor => StreamMessage::Corridor(d(payload)?),
        Stream::Goal => StreamMessage::Goal(d(payload)?),
        Stream::Scan => StreamMessage::Scan(d(payload)?),
        Stream::MocapBodies => StreamMessage::Mocap(d(payload)?),
        Stream::Events => StreamMessage::Event(d(payload)?),
        Stream::CmdVel => StreamMessage::Command(d(payload)?),
        _ => return Ok(None),
    }))
}

/// The stream a key of `robot` names (`push/<robot>/<suffix>`), if any.
pub fn stream_of_key(robot: &str, key: &str) -> Option<Stream> {
    push_proto::keys::parse_stream(key)
        .filter(|(r, _)| *r == robot)
        .map(|(_, s)| s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(stamp_ns: u64) -> Option<msg::Header> {
        Some(msg::Header {
            stamp_ns,
            seq: 0,
            frame_id: "world".into(),
        })
    }

    fn state(stamp_ns: u64, episode: u64, robot_x: f64, object_x: f64) -> msg::PushState {
        msg::PushState {
            header: header(stamp_ns),
            robot: Some(msg::RobotState {
                x: robot_x,
                y: 0.5,
                theta: std::f64::consts::FRAC_PI_2,
                ..Default::default()
            }),
            object: Some(msg::ObjectState {
                x: object_x,
                y: 1.5,
                theta: 0.25,
                ..Default::default()
            }),
            contact: None,
            episode,
        }
    }

    fn builder() -> SceneBuilder {
        SceneBuilder::new(
            SceneConfig::for_robot("husky0"),
            WorldConfig::default_world(),
        )
    }

    fn entities(o: &Output) -> &[SceneEntity] {
        match &o.message {
            ViewMessage::Scene(s) => &s.entities,
            other => panic!("{} is not a scene: {other:?}", o.topic),
        }
    }

    #[test]
    fn the_state_draws_the_robot_its_bumper_arc_and_the_box_where_they_are() {
        let mut b = builder();
        let out = b.convert(&StreamMessage::State(state(1_000_000_000, 1, 2.0, 2.2)));
        let topics: Vec<&str> = out.iter().map(|o| o.topic.as_str()).collect();
        assert_eq!(
            topics,
            [
                "/husky0/scene/robot",
                "/husky0/scene/trail",
                "/husky0/tf",
                "/husky0/velocity"
            ]
        );
        let e = &entities(&out[0])[0];
        assert_eq!(e.frame_id, WORLD_FRAME);
        let world = WorldConfig::default_world();
        let robot = e.cubes[0].pose.unwrap();
        assert_eq!(robot.position.unwrap().x, 2.0);
        let size = e.cubes[1].size.unwrap();
        assert_eq!((size.x, size.y), (world.object.width, world.object.length));
        // The arc is on the bumper circle, ±35° about the heading (here +y).
        let arc = &e.lines[0].points;
        let radius = world.robot.bumper_radius();
        for p in arc {
            let d = (p.x - 2.0).hypot(p.y - 0.5);
            assert!((d - radius).abs() < 1e-12, "{d}");
        }
        let first = (arc[0].y - 0.5).atan2(arc[0].x - 2.0);
        let last = (arc[arc.len() - 1].y - 0.5).atan2(arc[arc.len() - 1].x - 2.0);
        let half = world.robot.bumper_half_angle_deg.to_radians();
        assert!((first - (std::f64::consts::FRAC_PI_2 - half)).abs() < 1e-12);
        assert!((last - (std::f64::consts::FRAC_PI_2 + half)).abs() < 1e-12);
        // The robot's frame: a rotation of θ about z.
        let ViewMessage::Transforms(tf) = &out[2].message else {
            panic!("no transforms")
        };
        let q = tf.transforms[0].rotation.unwrap();
        assert!((2.0 * q.z.atan2(q.w) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert_eq!(tf.transforms[1].child_frame_id, "husky0/box");
    }

    /// The primitive's axis (z) turned by `q` lies along ±`want`.
    fn assert_axis(q: Quaternion, want: [f64; 3]) {
        let axis = [
            2.0 * (q.x * q.z + q.w * q.y),
            2.0 * (q.y * q.z - q.w * q.x),
            1.0 - 2.0 * (q.x * q.x + q.y * q.y),
        ];
        let dot: f64 = axis.iter().zip(want).map(|(a, w)| a * w).sum();
        assert!(
            (dot.abs() - 1.0).abs() < 1e-12,
            "{axis:?} against ±{want:?}"
        );
    }

    #[test]
    fn a_cylinder_is_drawn_lying_with_its_axis_along_the_objects_y() {
        let world = WorldConfig::load(std::path::Path::new("cylinder")).unwrap();
        let mut b = SceneBuilder::new(SceneConfig::for_robot("husky0"), world.clone());
        let out = b.convert(&StreamMessage::State(state(1_000_000_000, 1, 2.0, 2.2)));
        let e = &entities(&out[0])[0];
        assert_eq!(e.cubes.len(), 1, "the robot only");
        let c = &e.cylinders[0];
        let size = c.size.unwrap();
        assert_eq!((size.x, size.y, size.z), (0.30, 0.30, 0.45));
        let pose = c.pose.unwrap();
        assert_eq!(pose.position.unwrap().z, 0.15, "resting on the floor");
        // The primitive's axis (z) turned by the orientation lies along the object's y axis:
        // heading 0.25 rad, so (-sin 0.25, cos 0.25, 0).
        let want = [-(0.25f64).sin(), (0.25f64).cos(), 0.0];
        assert_axis(pose.orientation.unwrap(), want);
    }

    #[test]
    fn a_cylinder_with_its_axis_along_x_is_drawn_with_its_end_to_the_bumper() {
        let world = WorldConfig::load(std::path::Path::new("cylinder-end")).unwrap();
        let mut b = SceneBuilder::new(SceneConfig::for_robot("husky0"), world.clone());
        let out = b.convert(&StreamMessage::State(state(1_000_000_000, 1, 2.0, 2.2)));
        let c = &entities(&out[0])[0].cylinders[0];
        let size = c.size.unwrap();
        assert_eq!((size.x, size.y, size.z), (0.30, 0.30, 0.45));
        let pose = c.pose.unwrap();
        assert_eq!(pose.position.unwrap().z, 0.15, "resting on the floor");
        // Heading 0.25 rad: the axis is (cos 0.25, sin 0.25, 0).
        let want = [(0.25f64).cos(), (0.25f64).sin(), 0.0];
        assert_axis(pose.orientation.unwrap(), want);
    }

    #[test]
    fn states_faster_than_the_scene_rate_are_left_out_and_a_new_episode_clears_the_trails() {
        let mut b = builder();
        let t0 = 5_000_000_000;
        assert!(!b
            .convert(&StreamMessage::State(state(t0, 1, 0.0, 0.5)))
            .is_empty());
        // 120 Hz: the next three fall inside the 30 Hz period.
        for i in 1..=3u64 {
            let out = b.convert(&StreamMessage::State(state(
                t0 + i * 8_333_333,
                1,
                0.0,
                0.5,
            )));
            assert!(out.is_empty(), "{i}");
        }
        let out = b.convert(&StreamMessage::State(state(t0 + 40_000_000, 1, 0.1, 0.6)));
        assert_eq!(entities(&out[1])[0].lines[0].points.len(), 2);
        assert_eq!(b.stats().decimated, 3);
        // A new episode starts a new trail, even with an older stamp (a reset clock).
        let out = b.convert(&StreamMessage::State(state(1, 2, 3.0, 3.5)));
        assert_eq!(entities(&out[1])[0].lines[0].points.len(), 1);
    }

    #[test]
    fn a_non_finite_state_draws_nothing_and_is_counted() {
        let mut b = builder();
        let out = b.convert(&StreamMessage::State(state(1, 1, f64::NAN, 0.0)));
        assert!(out.is_empty());
        assert_eq!(b.stats().skipped, 1);
    }

    fn trajectory(cost: f64, y: f64) -> msg::Trajectory2D {
        let poses = (0..5)
            .map(|i| msg::Pose2D {
                x: i as f64 * 0.1,
                y,
                theta: 0.0,
            })
            .collect::<Vec<_>>();
        msg::Trajectory2D {
            robot: poses.clone(),
            object: poses,
            cost,
            weight: 0.0,
            sample: 0,
        }
    }

    #[test]
    fn sampled_trajectories_run_from_green_for_the_cheapest_to_red_for_the_dearest() {
        let mut b = builder();
        let d = msg::ControllerDiagnostics {
            header: header(7),
            chosen: Some(trajectory(0.0, 0.0)),
            samples: vec![
                trajectory(10.0, 0.1),
                trajectory(30.0, 0.2),
                trajectory(20.0, 0.3),
            ],
            ..Default::default()
        };
        let out = b.convert(&StreamMessage::Diagnostics(msg::ControllerDiagnostics {
            goal: Some(msg::Goal {
                header: header(7),
                x: 3.0,
                y: 0.0,
                tolerance: 0.03,
            }),
            ..d
        }));
        assert_eq!(
            out[1].topic, "/husky0/scene/goal",
            "the goal the controller pushes to"
        );
        let lines = &entities(&out[0])[0].lines;
        assert_eq!(
            lines.len(),
            3 + 2,
            "3 samples, the chosen robot and box paths"
        );
        let c = |i: usize| lines[i].color.unwrap();
        assert_eq!((c(0).r, c(0).g), (0.0, 1.0), "cheapest is green");
        assert_eq!((c(1).r, c(1).g), (1.0, 0.0), "dearest is red");
        assert_eq!((c(2).r, c(2).g), (1.0, 1.0), "the middle is yellow");
        assert_eq!(lines[3].points.len(), 5);
        assert_eq!(c(3), palette::CHOSEN_ROBOT);
    }

    #[test]
    fn the_corridor_gives_its_path_at_most_48_circles_and_the_clearance_grid() {
        let mut b = builder();
        let path = (0..200)
            .map(|i| msg::CorridorPoint {
                x: i as f64 * 0.05,
                y: 0.0,
                heading: 0.0,
                radius: 0.8,
            })
            .collect();
        let grid = msg::FloatGrid {
            resolution: 0.1,
            width: 3,
            height: 2,
            origin: Some(msg::Pose2D {
                x: -1.0,
                y: -2.0,
                theta: 0.0,
            }),
            values: vec![0.0, 0.5, 1.0, 1.5, 2.0, 2.5],
        };
        let c = msg::Corridor {
            header: header(9),
            path,
            clearance: Some(grid.clone()),
            ..Default::default()
        };
        let out = b.convert(&StreamMessage::Corridor(c.clone()));
        let lines = &entities(&out[0])[0].lines;
        assert_eq!(lines[0].points.len(), 200);
        let circles = lines.len() - 1;
        assert!((40..=MAX_CORRIDOR_CIRCLES).contains(&circles), "{circles}");
        let ViewMessage::Grid(g) = &out[1].message else {
            panic!("no grid")
        };
        assert_eq!((g.column_count, g.row_stride, g.cell_stride), (3, 12, 4));
        assert_eq!(&g.data[20..24], &2.5f32.to_le_bytes());
        // A grid whose size does not match its values is not drawn; the corridor still is.
        let mut bad = c;
        bad.clearance = Some(msg::FloatGrid { width: 4, ..grid });
        let out = b.convert(&StreamMessage::Corridor(bad));
        assert_eq!(out.len(), 1);
    }

    #[test]
    fn the_scan_is_drawn_at_the_sensor_with_no_returns_as_zero() {
        let mut b = builder();
        let s = msg::LaserScan {
            header: header(3),
            sensor_pose: Some(msg::Pose2D {
                x: 1.0,
                y: 2.0,
                theta: 0.5,
            }),
            angle_min: -1.0,
            angle_max: 1.0,
            angle_increment: 0.5,
            range_min: 0.1,
            range_max: 10.0,
            ranges: vec![1.0, f32::INFINITY, 3.0, 4.0, 5.0],
        };
        let out = b.convert(&StreamMessage::Scan(s));
        let ViewMessage::Scan(fg) = &out[0].message else {
            panic!("no scan")
        };
        assert_eq!((fg.start_angle, fg.end_angle), (-1.0, 1.0));
        assert_eq!(fg.ranges, [1.0, 0.0, 3.0, 4.0, 5.0]);
        assert!(fg.ranges.iter().all(|r| r.is_finite()));
    }

    #[test]
    fn events_are_logs_and_an_episode_start_clears_the_last_episodes_drawings() {
        let mut b = builder();
        let e = msg::EpisodeEvent {
            header: header(11),
            kind: msg::EventKind::Collision as i32,
            episode: 4,
            reason: "collision".into(),
            detail: "robot hit obstacle 2".into(),
            ..Default::default()
        };
        let out = b.convert(&StreamMessage::Event(e.clone()));
        let ViewMessage::Log(l) = &out[0].message else {
            panic!("no log")
        };
        assert_eq!(l.level, log::Level::Error as i32);
        assert_eq!(l.message, "episode 4: collision: robot hit obstacle 2");
        let kind = msg::EventKind::ContactLost;
        assert_eq!(
            event_text(2, kind, "off_bumper", ""),
            "episode 2: contact lost: off_bumper"
        );
        assert_eq!(
            event_text(2, msg::EventKind::Timeout, "timeout", ""),
            "episode 2: timeout"
        );
        let start = msg::EpisodeEvent {
            kind: msg::EventKind::EpisodeStart as i32,
            ..e
        };
        let out = b.convert(&StreamMessage::Event(start));
        assert_eq!(out.len(), 3);
        assert!(matches!(&out[1].message, ViewMessage::Scene(s) if s.deletions.len() == 1));
    }

    #[test]
    fn keys_name_their_streams_only_under_the_robot() {
        assert_eq!(
            stream_of_key("husky0", "push/husky0/state"),
            Some(Stream::State)
        );
        assert_eq!(
            stream_of_key("husky0", "push/husky0/mppi/diag"),
            Some(Stream::MppiDiag)
        );
        assert_eq!(stream_of_key("husky0", "push/husky1/state"), None);
        assert_eq!(stream_of_key("husky0", "push/husky0/alive/sim/x"), None);
    }

    #[test]
    fn every_scene_message_names_a_schema_that_its_descriptor_set_defines() {
        use prost::Message;
        let mut b = builder();
        let mut out = b.convert(&StreamMessage::State(state(1, 1, 0.0, 0.5)));
        out.push(b.world_scene(1));
        for o in out {
            let schema = o.message.schema().unwrap();
            assert_eq!(schema.encoding, "protobuf");
            let set = prost_types_set(&schema.data);
            let short = schema
                .name
                .trim_start_matches("foxglove.")
                .trim_start_matches("push.v1.");
            assert!(
                set.iter().any(|n| n == short),
                "{} not in its descriptor set",
                schema.name
            );
            // The bytes decode back to the message they came from.
            let bytes = o.message.encode();
            let back = match &o.message {
                ViewMessage::Scene(_) => ViewMessage::Scene(SceneUpdate::decode(&*bytes).unwrap()),
                ViewMessage::Transforms(_) => {
                    ViewMessage::Transforms(FrameTransforms::decode(&*bytes).unwrap())
                }
                ViewMessage::Velocity(_) => {
                    ViewMessage::Velocity(msg::VelocityCommand::decode(&*bytes).unwrap())
                }
                other => panic!("unexpected {other:?}"),
            };
            assert_eq!(back, o.message);
        }
    }

    #[test]
    fn the_shipped_foxglove_layout_names_only_topics_the_view_writes() {
        let layout: serde_json::Value =
            serde_json::from_str(include_str!("../foxglove-layout.json")).unwrap();
        let written: Vec<String> = builder().topics().into_iter().map(|(t, _)| t).collect();
        let panels = layout["configById"].as_object().unwrap();
        let mut named = Vec::new();
        for panel in panels.values() {
            if let Some(topics) = panel["topics"].as_object() {
                named.extend(topics.keys().cloned());
            }
            for path in panel["paths"].as_array().into_iter().flatten() {
                let value = path["value"].as_str().unwrap();
                named.push(value.split('.').next().unwrap().to_string());
            }
            if let Some(t) = panel["topicToRender"].as_str() {
                named.push(t.to_string());
            }
        }
        assert!(named.len() >= 10, "{named:?}");
        for t in &named {
            assert!(
                written.contains(t),
                "the layout names {t}, which the view does not write"
            );
        }
    }

    /// The message names a FileDescriptorSet defines (decoded with prost's own descriptor types).
    fn prost_types_set(data: &[u8]) -> Vec<String> {
        use prost::Message;
        #[derive(Clone, PartialEq, prost::Message)]
        struct Set {
            #[prost(message, repeated, tag = "1")]
            file: Vec<File>,
        }
        #[derive(Clone, PartialEq, prost::Message)]
        struct File {
            #[prost(message, repeated, tag = "4")]
            message_type: Vec<Descriptor>,
        }
        #[derive(Clone, PartialEq, prost::Message)]
        struct Descriptor {
            #[prost(string, optional, tag = "1")]
            name: Option<String>,
        }
        Set::decode(data)
            .unwrap()
            .file
            .into_iter()
            .flat_map(|f| f.message_type)
            .filter_map(|d| d.name)
            .collect()
    }
}
