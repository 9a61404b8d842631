//! World files: robot and box parameters, per-episode variability, physics settings, LiDAR,
//! obstacles and start poses. TOML; a world file only states what differs from the default world
//! (`worlds/default.toml`, embedded), and every error names the field.

use crate::geometry::OrientedRect;
use crate::kinematics::RobotLimits;
use crate::Pose2;
use serde::{Deserialize, Serialize};
use std::path::Path;
use thiserror::Error;

/// The default world of DESIGN.md, embedded so every binary runs without files.
pub const DEFAULT_WORLD_TOML: &str = include_str!("../worlds/default.toml");

/// Worlds built into every binary, by name: `--world obstacles-1` needs no file. Each is the TOML
/// in `worlds/<name>.toml`, overlaid on the default world.
pub const BUILTIN_WORLDS: [(&str, &str); 18] = [
    ("default", ""),
    ("obstacles-1", include_str!("../worlds/obstacles-1.toml")),
    ("obstacles-2", include_str!("../worlds/obstacles-2.toml")),
    ("cylinder", include_str!("../worlds/cylinder.toml")),
    ("cylinder-end", include_str!("../worlds/cylinder-end.toml")),
    ("plastic-box", include_str!("../worlds/plastic-box.toml")),
    (
        "corridor-turn",
        include_str!("../worlds/corridor-turn.toml"),
    ),
    ("strewn", include_str!("../worlds/strewn.toml")),
    ("dead-end", include_str!("../worlds/dead-end.toml")),
    ("wall-goal", include_str!("../worlds/wall-goal.toml")),
    ("slalom-a", include_str!("../worlds/slalom-a.toml")),
    ("door-a", include_str!("../worlds/door-a.toml")),
    ("gaps-a", include_str!("../worlds/gaps-a.toml")),
    ("slalom-b", include_str!("../worlds/slalom-b.toml")),
    ("door-b", include_str!("../worlds/door-b.toml")),
    ("gaps-b", include_str!("../worlds/gaps-b.toml")),
    ("lab", include_str!("../worlds/lab.toml")),
    ("mocap-room", include_str!("../worlds/mocap-room.toml")),
];

/// The passage suites' worlds (issue 51): `-a` are the tuning half (suite `passages`), `-b` the
/// held-out half (suite `passages-heldout`).
pub const PASSAGE_WORLDS: [&str; 6] = [
    "slalom-a", "door-a", "gaps-a", "slalom-b", "door-b", "gaps-b",
];

/// The clutter suite's worlds: the obstacle layouts a lab meets beyond Table 5.3's two.
pub const CLUTTER_WORLDS: [&str; 4] = ["corridor-turn", "strewn", "dead-end", "wall-goal"];

/// Why a world could not be loaded.
#[derive(Debug, Error)]
pub enum WorldError {
    /// Neither a world file nor a built-in world's name.
    #[error("no world file {path} and no built-in world of that name (built in: {known})")]
    Unknown {
        /// What was asked for.
        path: String,
        /// The built-in worlds' names.
        known: String,
    },
    /// The file could not be read.
    #[error("cannot read world file {path}: {source}")]
    Read {
        /// Path.
        path: String,
        /// OS error.
        source: std::io::Error,
    },
    /// Not valid TOML.
    #[error("world {origin}: {message}")]
    Syntax {
        /// File name or "default".
        origin: String,
        /// Parser message (with line and column).
        message: String,
    },
    /// A field has the wrong type or is unknown.
    #[error("world {origin}: field `{field}`: {message}")]
    Field {
        /// File name.
        origin: String,
        /// Dotted path of the field.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// A value is out of its physical range.
    #[error("world: field `{field}` {reason}")]
    Invalid {
        /// Dotted path of the field.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
}

/// The Husky with its round bumper.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotParams {
    /// L_husky, m. The bumper is a circle of radius L_husky / 2 about the robot centre.
    pub length: f64,
    /// W_husky, m.
    pub width: f64,
    /// Half the angle the bumper covers, degrees (Eq 4.14: 35°).
    pub bumper_half_angle_deg: f64,
    /// Velocity and acceleration limits.
    pub limits: RobotLimits,
}

impl RobotParams {
    /// Bumper radius L_husky / 2.
    pub fn bumper_radius(&self) -> f64 {
        self.length / 2.0
    }
}

/// What the pushed object is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ObjectShape {
    /// A box sliding quasi-statically on the floor (the thesis's objects).
    #[default]
    Box,
    /// A cylinder lying on its side (App. B.1), its axis along the object's y axis or its x
    /// axis ([`CylinderAxis`]): it rolls across its axis, keeps rolling when the pusher stops
    /// and slides only when pushed along its axis or turned.
    Cylinder,
}

/// Which way a lying cylinder's axis points in the object frame. The bumper pushes the object's
/// −x face, so with `y` it meets the curved side and rolls the cylinder ahead of it; with `x` it
/// meets a flat end and slides the cylinder along its axis, and the sideways part of a push rolls
/// it across (the thesis's App. B.1: "the cylinder can roll off the bumper (not only slide)").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CylinderAxis {
    /// Across the push: the face the bumper meets is the curved side, `length` long.
    #[default]
    Y,
    /// Along the push: the bumper meets an end, `length` (the diameter) across.
    X,
}

impl CylinderAxis {
    /// `v` of the object frame in the frame of the line the cylinder rests on, where the line
    /// runs along y and the cylinder rolls along x (the frame of an axis along y); the map is its
    /// own inverse.
    pub fn to_line_frame(self, v: nalgebra::Vector2<f64>) -> nalgebra::Vector2<f64> {
        match self {
            CylinderAxis::Y => v,
            CylinderAxis::X => nalgebra::Vector2::new(v.y, v.x),
        }
    }

    /// The unit direction it rolls along in the object frame: across its axis.
    pub fn rolling_direction(self) -> nalgebra::Vector2<f64> {
        self.to_line_frame(nalgebra::Vector2::x())
    }
}

impl ObjectShape {
    /// Its name in world files and cards.
    pub fn as_str(self) -> &'static str {
        match self {
            ObjectShape::Box => "box",
            ObjectShape::Cylinder => "cylinder",
        }
    }
}

/// The pushed object. Seen from above both shapes are a rectangle `width` × `length`: the
/// footprint every collision check, contact term and plot uses.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectParams {
    /// Box or cylinder.
    #[serde(default)]
    pub shape: ObjectShape,
    /// Length of the pushed face (object y axis), m; a cylinder's axial length when its axis
    /// is along y, its diameter when along x.
    pub length: f64,
    /// Depth along the push direction (object x axis), W_box, m; a cylinder's diameter when its
    /// axis is along y, its axial length when along x.
    pub width: f64,
    /// Height, m (for display); a cylinder's is its diameter.
    pub height: f64,
    /// Mass, kg.
    pub mass: f64,
    /// A cylinder's moment of inertia about its axis as a fraction of m r² (1: a thin-walled
    /// tube, 0.5: a solid cylinder). It sets how far it rolls on: rolling resistance decelerates
    /// it at μ_roll g / (1 + k).
    #[serde(default = "default_inertia_ratio")]
    pub inertia_ratio: f64,
    /// A cylinder's axis in the object frame (`y`, the default, or `x`); unused for a box.
    #[serde(default)]
    pub axis: CylinderAxis,
}

fn default_inertia_ratio() -> f64 {
    1.0
}

impl ObjectParams {
    /// Half extent along the object's x axis (push direction).
    pub fn half_x(&self) -> f64 {
        self.width / 2.0
    }
    /// Half extent along the object's y axis (the pushed face).
    pub fn half_y(&self) -> f64 {
        self.length / 2.0
    }
    /// A cylinder's half axial length: half the line it rests on the floor with.
    pub fn half_axis(&self) -> f64 {
        match self.axis {
            CylinderAxis::Y => self.half_y(),
            CylinderAxis::X => self.half_x(),
        }
    }
    /// A cylinder's diameter: its extent across the axis.
    pub fn diameter(&self) -> f64 {
        match self.axis {
            CylinderAxis::Y => self.width,
            CylinderAxis::X => self.length,
        }
    }
    /// Whether a push from behind rolls the object ahead along the push direction: a cylinder
    /// with its axis across it (then the object moves only along its rolling line, see
    /// [`crate::geometry::closest_approach_along_heading`]).
    pub fn rolls_ahead(&self) -> bool {
        self.shape == ObjectShape::Cylinder && self.axis == CylinderAxis::Y
    }
}

/// Ranges the per-episode parameters are drawn from (uniformly).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Variability {
    /// Bumper–box friction μ_c range.
    pub contact_friction: [f64; 2],
    /// Centre-of-friction offset bound on each axis, m.
    pub cof_offset: f64,
    /// Range of the factor on the limit-surface constant c.
    pub c_scale: [f64; 2],
    /// Floor friction range (sets forces, not motion).
    pub floor_friction: [f64; 2],
    /// A cylinder's rolling-resistance coefficient range (unused for a box).
    #[serde(default = "default_rolling_resistance")]
    pub rolling_resistance: [f64; 2],
}

fn default_rolling_resistance() -> [f64; 2] {
    [0.02, 0.02]
}

/// Integration settings.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhysicsParams {
    /// Control step, s.
    pub control_dt: f64,
    /// Substeps per control step.
    pub substeps: u32,
    /// A command older than this (s) stops the robot, as the real base does.
    pub command_timeout: f64,
    /// Gap (m) below which robot and box count as in contact for reporting.
    pub contact_report_tolerance: f64,
}

impl PhysicsParams {
    /// Substep length, s.
    pub fn substep_dt(&self) -> f64 {
        self.control_dt / self.substeps as f64
    }
}

/// The 2D LiDAR.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LidarParams {
    /// Number of beams.
    pub beams: u32,
    /// Field of view, degrees, centred on the robot's heading.
    pub fov_deg: f64,
    /// Shortest range, m.
    pub range_min: f64,
    /// Longest range, m.
    pub range_max: f64,
    /// Gaussian range noise, m (0: none).
    pub noise_std: f64,
    /// Scan rate, Hz.
    pub rate_hz: f64,
    /// Whether the box shows up in scans.
    pub sees_object: bool,
}

/// Mocap-like noise on the published states.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StateNoise {
    /// Position noise, m.
    pub position_std: f64,
    /// Heading noise, rad.
    pub angle_std: f64,
}

/// A rectangular obstacle.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Obstacle {
    /// Centre x, m.
    pub x: f64,
    /// Centre y, m.
    pub y: f64,
    /// Orientation, rad.
    #[serde(default)]
    pub theta: f64,
    /// Extent along its own x axis, m.
    pub size_x: f64,
    /// Extent along its own y axis, m.
    pub size_y: f64,
}

impl Obstacle {
    /// As a rectangle.
    pub fn rect(&self) -> OrientedRect {
        OrientedRect::new(
            Pose2::new(self.x, self.y, self.theta),
            self.size_x / 2.0,
            self.size_y / 2.0,
        )
    }
}

/// Start poses of robot and box.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartPoses {
    /// Robot pose.
    pub robot: Pose2,
    /// Object pose.
    pub object: Pose2,
}

/// A whole world.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldConfig {
    /// Robot.
    pub robot: RobotParams,
    /// Box.
    pub object: ObjectParams,
    /// Per-episode variability.
    pub variability: Variability,
    /// Integration.
    pub physics: PhysicsParams,
    /// LiDAR.
    pub lidar: LidarParams,
    /// Published-state noise.
    pub state_noise: StateNoise,
    /// Obstacles.
    #[serde(default)]
    pub obstacles: Vec<Obstacle>,
    /// Start poses.
    pub start: StartPoses,
}

/// What a controller or the planner needs of the robot and the box: their footprints and the
/// bumper, as the world states them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PushGeometry {
    /// L_husky, m: the robot's length (the bumper circle has radius L_husky / 2).
    pub robot_length: f64,
    /// W_husky, m (Eq 4.13).
    pub robot_width: f64,
    /// Bumper half angle, degrees (Eq 4.14: 35°).
    pub bumper_half_angle_deg: f64,
    /// Box extents along its x axis (the push direction, W_box) and its y axis (the pushed
    /// face), m.
    pub object_size: [f64; 2],
}

impl Default for PushGeometry {
    /// The default world's robot and box.
    fn default() -> Self {
        WorldConfig::default_world().push_geometry()
    }
}

/// Overlays `over` onto `base`: tables merge key by key, everything else replaces.
fn merge(base: &mut toml::Value, over: toml::Value) {
    match (base, over) {
        (toml::Value::Table(b), toml::Value::Table(o)) => {
            for (k, v) in o {
                match b.get_mut(&k) {
                    Some(bv) => merge(bv, v),
                    None => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (b, o) => *b = o,
    }
}

fn parse_value(text: &str, origin: &str) -> Result<toml::Value, WorldError> {
    text.parse::<toml::Table>()
        .map(toml::Value::Table)
        .map_err(|e| WorldError::Syntax {
            origin: origin.to_string(),
            message: e.to_string(),
        })
}

impl WorldConfig {
    /// The robot's and the box's geometry in this world.
    pub fn push_geometry(&self) -> PushGeometry {
        PushGeometry {
            robot_length: self.robot.length,
            robot_width: self.robot.width,
            bumper_half_angle_deg: self.robot.bumper_half_angle_deg,
            object_size: [self.object.width, self.object.length],
        }
    }

    /// The default world.
    pub fn default_world() -> Self {
        // The embedded default is checked by a unit test; should it ever fail to parse, the
        // error is reported by `from_toml_str` on the same text.
        match Self::from_toml_str("", "default") {
            Ok(w) => w,
            Err(e) => panic!("embedded default world is invalid: {e}"),
        }
    }

    /// Parses a world given as TOML text overlaid on the default world.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, WorldError> {
        let mut value = parse_value(DEFAULT_WORLD_TOML, "default")?;
        merge(&mut value, parse_value(text, origin)?);
        let world: WorldConfig =
            serde_path_to_error::deserialize(value).map_err(|e| WorldError::Field {
                origin: origin.to_string(),
                field: e.path().to_string(),
                message: e.inner().to_string(),
            })?;
        world.validate()?;
        Ok(world)
    }

    /// Loads a world file, or a built-in world by name ([`BUILTIN_WORLDS`]).
    pub fn load(path: &Path) -> Result<Self, WorldError> {
        if let Some((name, text)) = BUILTIN_WORLDS
            .iter()
            .find(|(n, _)| Some(*n) == path.to_str())
        {
            return Self::from_toml_str(text, name);
        }
        if !path.exists() {
            return Err(WorldError::Unknown {
                path: path.display().to_string(),
                known: BUILTIN_WORLDS
                    .iter()
                    .map(|(n, _)| *n)
                    .collect::<Vec<_>>()
                    .join(", "),
            });
        }
        let text = std::fs::read_to_string(path).map_err(|source| WorldError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// Loads `path`, or the default world when `None`.
    pub fn load_or_default(path: Option<&Path>) -> Result<Self, WorldError> {
        match path {
            Some(p) => Self::load(p),
            None => Ok(Self::default_world()),
        }
    }

    /// Checks physical ranges.
    pub fn validate(&self) -> Result<(), WorldError> {
        fn positive(field: &'static str, v: f64) -> Result<(), WorldError> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(WorldError::Invalid {
                    field,
                    reason: format!("must be positive and finite, got {v}"),
                })
            }
        }
        fn range(field: &'static str, r: [f64; 2], lo: f64, hi: f64) -> Result<(), WorldError> {
            if r[0].is_finite() && r[1].is_finite() && lo <= r[0] && r[0] <= r[1] && r[1] <= hi {
                Ok(())
            } else {
                Err(WorldError::Invalid {
                    field,
                    reason: format!("must be [min, max] within [{lo}, {hi}], got {r:?}"),
                })
            }
        }
        positive("robot.length", self.robot.length)?;
        positive("robot.width", self.robot.width)?;
        if !(0.0..=180.0).contains(&self.robot.bumper_half_angle_deg) {
            return Err(WorldError::Invalid {
                field: "robot.bumper_half_angle_deg",
                reason: "must be within [0, 180]".into(),
            });
        }
        let l = &self.robot.limits;
        positive("robot.limits.v_max", l.v_max)?;
        positive("robot.limits.omega_max", l.omega_max)?;
        positive("robot.limits.accel_max", l.accel_max)?;
        positive("robot.limits.alpha_max", l.alpha_max)?;
        if !(l.v_min.is_finite() && l.v_min <= l.v_max) {
            return Err(WorldError::Invalid {
                field: "robot.limits.v_min",
                reason: "must be finite and at most v_max".into(),
            });
        }
        positive("object.length", self.object.length)?;
        positive("object.width", self.object.width)?;
        positive("object.height", self.object.height)?;
        positive("object.mass", self.object.mass)?;
        range(
            "variability.contact_friction",
            self.variability.contact_friction,
            0.0,
            10.0,
        )?;
        range("variability.c_scale", self.variability.c_scale, 1e-3, 100.0)?;
        range(
            "variability.floor_friction",
            self.variability.floor_friction,
            0.0,
            10.0,
        )?;
        range(
            "variability.rolling_resistance",
            self.variability.rolling_resistance,
            1e-4,
            1.0,
        )?;
        if !(self.object.inertia_ratio.is_finite()
            && (0.0..=2.0).contains(&self.object.inertia_ratio))
        {
            return Err(WorldError::Invalid {
                field: "object.inertia_ratio",
                reason: format!("must be within [0, 2], got {}", self.object.inertia_ratio),
            });
        }
        if self.object.shape == ObjectShape::Cylinder
            && (self.object.height - self.object.diameter()).abs() > 1e-9
        {
            let across = match self.object.axis {
                CylinderAxis::Y => "width",
                CylinderAxis::X => "length",
            };
            return Err(WorldError::Invalid {
                field: "object.height",
                reason: format!(
                    "a cylinder's height is its diameter, `{across}` ({}), got {}",
                    self.object.diameter(),
                    self.object.height
                ),
            });
        }
        if self.object.shape == ObjectShape::Cylinder
            && self.variability.rolling_resistance[0] >= self.variability.floor_friction[0]
        {
            return Err(WorldError::Invalid {
                field: "variability.rolling_resistance",
                reason: "must stay below the floor friction: a cylinder that slides more easily \
                         than it rolls is a box"
                    .into(),
            });
        }
        let max_offset = self.object.half_x().min(self.object.half_y()) / 2.0;
        if !(0.0..=max_offset).contains(&self.variability.cof_offset) {
            return Err(WorldError::Invalid {
                field: "variability.cof_offset",
                reason: format!("must be within [0, {max_offset}]"),
            });
        }
        positive("physics.control_dt", self.physics.control_dt)?;
        if self.physics.substeps == 0 || self.physics.substeps > 10_000 {
            return Err(WorldError::Invalid {
                field: "physics.substeps",
                reason: "must be within [1, 10000]".into(),
            });
        }
        positive("physics.command_timeout", self.physics.command_timeout)?;
        positive(
            "physics.contact_report_tolerance",
            self.physics.contact_report_tolerance,
        )?;
        if self.lidar.beams == 0 || self.lidar.beams > 100_000 {
            return Err(WorldError::Invalid {
                field: "lidar.beams",
                reason: "must be within [1, 100000]".into(),
            });
        }
        positive("lidar.fov_deg", self.lidar.fov_deg)?;
        positive("lidar.range_max", self.lidar.range_max)?;
        positive("lidar.rate_hz", self.lidar.rate_hz)?;
        if !(self.lidar.range_min >= 0.0 && self.lidar.range_min < self.lidar.range_max) {
            return Err(WorldError::Invalid {
                field: "lidar.range_min",
                reason: "must be within [0, range_max)".into(),
            });
        }
        if !(self.lidar.noise_std >= 0.0 && self.lidar.noise_std.is_finite()) {
            return Err(WorldError::Invalid {
                field: "lidar.noise_std",
                reason: "must be non-negative".into(),
            });
        }
        if !(self.state_noise.position_std >= 0.0 && self.state_noise.angle_std >= 0.0) {
            return Err(WorldError::Invalid {
                field: "state_noise",
                reason: "standard deviations must be non-negative".into(),
            });
        }
        for o in &self.obstacles {
            positive("obstacles.size_x", o.size_x)?;
            positive("obstacles.size_y", o.size_y)?;
            if !(o.x.is_finite() && o.y.is_finite() && o.theta.is_finite()) {
                return Err(WorldError::Invalid {
                    field: "obstacles",
                    reason: "pose must be finite".into(),
                });
            }
        }
        for (field, p) in [
            ("start.robot", &self.start.robot),
            ("start.object", &self.start.object),
        ] {
            if !(p.x.is_finite() && p.y.is_finite() && p.theta.is_finite()) {
                return Err(WorldError::Invalid {
                    field,
                    reason: "must be finite".into(),
                });
            }
        }
        Ok(())
    }

    /// The same world with no per-episode variability (nominal parameters, no noise): for tests of
    /// the physics itself.
    pub fn nominal(mut self) -> Self {
        let mid = |r: [f64; 2]| (r[0] + r[1]) / 2.0;
        let v = &mut self.variability;
        v.contact_friction = [mid(v.contact_friction); 2];
        v.c_scale = [mid(v.c_scale); 2];
        v.floor_friction = [mid(v.floor_friction); 2];
        v.rolling_resistance = [mid(v.rolling_resistance); 2];
        v.cof_offset = 0.0;
        self.lidar.noise_std = 0.0;
        self.state_noise = StateNoise {
            position_std: 0.0,
            angle_std: 0.0,
        };
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_unknown_world_name_lists_the_built_in_ones() {
        let e = WorldConfig::load(Path::new("obstacles-9")).expect_err("unknown");
        let text = e.to_string();
        assert!(
            text.contains("obstacles-9") && text.contains("default, obstacles-1, obstacles-2"),
            "{text}"
        );
        assert!(WorldConfig::load(Path::new("obstacles-2")).is_ok());
    }

    #[test]
    fn default_world_parses_and_matches_the_thesis() {
        let w = WorldConfig::from_toml_str("", "default").unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(w.object.width, 0.32);
        assert_eq!(w.object.length, 0.48);
        assert_eq!(w.robot.bumper_radius(), 0.495);
        assert_eq!(w.physics.substeps, 12);
        assert!(w.obstacles.is_empty());
        assert_eq!(w.object.shape, ObjectShape::Box);
        for (name, _) in BUILTIN_WORLDS {
            let b = WorldConfig::load(Path::new(name))
                .unwrap_or_else(|e| panic!("built-in world {name}: {e}"));
            assert_eq!(
                b.obstacles.is_empty(),
                !name.starts_with("obstacles")
                    && !CLUTTER_WORLDS.contains(&name)
                    && !PASSAGE_WORLDS.contains(&name)
                    && name != "mocap-room",
                "{name}"
            );
        }
        let c = WorldConfig::load(Path::new("cylinder")).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(c.object.shape, ObjectShape::Cylinder);
        assert_eq!((c.object.width, c.object.length), (0.30, 0.45));
    }

    #[test]
    fn overlay_changes_only_what_it_states() {
        let w = WorldConfig::from_toml_str(
            "[[obstacles]]\nx = 2.0\ny = 1.0\nsize_x = 0.5\nsize_y = 0.5\n[object]\nmass = 5.0",
            "t",
        )
        .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(w.obstacles.len(), 1);
        assert_eq!(w.object.mass, 5.0);
        assert_eq!(w.object.width, 0.32);
    }

    #[test]
    fn a_cylinder_is_as_high_as_it_is_wide_and_rolls_more_easily_than_it_slides() {
        let e = WorldConfig::from_toml_str(
            "[object]\nshape = \"cylinder\"\nwidth = 0.3\nheight = 0.4\nlength = 0.45",
            "w.toml",
        )
        .err()
        .map(|e| e.to_string());
        assert!(e.is_some_and(|m| m.contains("object.height")));
        let e = WorldConfig::from_toml_str(
            "[object]\nshape = \"cylinder\"\nwidth = 0.3\nheight = 0.3\n\
             [variability]\nrolling_resistance = [0.5, 0.6]",
            "w.toml",
        )
        .err()
        .map(|e| e.to_string());
        assert!(e.is_some_and(|m| m.contains("rolling_resistance")));
        let e = WorldConfig::from_toml_str("[object]\nshape = \"sphere\"", "w.toml")
            .err()
            .map(|e| e.to_string());
        assert!(e.is_some_and(|m| m.contains("object.shape")));
    }

    #[test]
    fn errors_name_the_field() {
        let e = WorldConfig::from_toml_str("[robot.limits]\nv_max = \"fast\"", "w.toml")
            .err()
            .map(|e| e.to_string());
        assert!(
            e.as_deref()
                .is_some_and(|m| m.contains("robot.limits.v_max")),
            "{e:?}"
        );
        let e = WorldConfig::from_toml_str("[object]\nmas = 4.0", "w.toml")
            .err()
            .map(|e| e.to_string());
        assert!(e.as_deref().is_some_and(|m| m.contains("mas")), "{e:?}");
        let e = WorldConfig::from_toml_str("[object]\nmass = -1.0", "w.toml")
            .err()
            .map(|e| e.to_string());
        assert!(
            e.as_deref().is_some_and(|m| m.contains("object.mass")),
            "{e:?}"
        );
        let e = WorldConfig::from_toml_str("[object\nmass = 1", "w.toml").err();
        assert!(matches!(e, Some(WorldError::Syntax { .. })));
    }
}
