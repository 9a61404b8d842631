//! Validation of decoded messages. A payload that decodes is not yet trusted: non-finite numbers,
//! a missing header or inconsistent sizes are rejected here, before any service uses the message.

use crate::msg::*;
use thiserror::Error;

/// Why a decoded message was rejected.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ValidationError {
    /// A required sub-message is absent.
    #[error("missing field `{0}`")]
    Missing(&'static str),
    /// A number is NaN or infinite.
    #[error("field `{0}` is not finite")]
    NonFinite(&'static str),
    /// Sizes that must agree do not.
    #[error("inconsistent sizes: {0}")]
    Size(String),
    /// A value outside its allowed range.
    #[error("field `{field}` out of range: {detail}")]
    Range {
        /// Field name.
        field: &'static str,
        /// What is wrong.
        detail: String,
    },
}

/// A message that can check its own content.
pub trait Validate {
    /// `Ok(())` when the message can be used as is.
    fn validate(&self) -> Result<(), ValidationError>;
}

fn finite(name: &'static str, v: f64) -> Result<(), ValidationError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ValidationError::NonFinite(name))
    }
}

fn all_finite32(name: &'static str, v: &[f32]) -> Result<(), ValidationError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(ValidationError::NonFinite(name))
    }
}

fn all_finite64(name: &'static str, v: &[f64]) -> Result<(), ValidationError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(ValidationError::NonFinite(name))
    }
}

fn header(h: &Option<Header>) -> Result<(), ValidationError> {
    h.as_ref()
        .map(|_| ())
        .ok_or(ValidationError::Missing("header"))
}

fn required<'a, T: Validate>(
    name: &'static str,
    m: &'a Option<T>,
) -> Result<&'a T, ValidationError> {
    let m = m.as_ref().ok_or(ValidationError::Missing(name))?;
    m.validate()?;
    Ok(m)
}

fn optional<T: Validate>(m: &Option<T>) -> Result<(), ValidationError> {
    m.as_ref().map_or(Ok(()), Validate::validate)
}

fn covariance(name: &'static str, cov: &[f64], dim: usize) -> Result<(), ValidationError> {
    if !cov.is_empty() && cov.len() != dim * dim {
        return Err(ValidationError::Size(format!(
            "{name} has {} values, expected 0 or {}",
            cov.len(),
            dim * dim
        )));
    }
    all_finite64(name, cov)
}

impl Validate for Header {
    fn validate(&self) -> Result<(), ValidationError> {
        Ok(())
    }
}

impl Validate for Pose2D {
    fn validate(&self) -> Result<(), ValidationError> {
        finite("x", self.x)?;
        finite("y", self.y)?;
        finite("theta", self.theta)
    }
}

impl Validate for RobotState {
    fn validate(&self) -> Result<(), ValidationError> {
        header(&self.header)?;
        all_finite64("robot", &[self.x, self.y, self.theta, self.v, self.omega])?;
        covariance("robot.covariance", &self.covariance, 5)
    }
}

impl Validate for ObjectState {
    fn validate(&self) -> Result<(), ValidationError> {
        header(&self.header)?;
        all_finite64(
            "object",
            &[self.x, self.y, self.theta, self.vx, self.vy, self.omega],
        )?;
        covariance("object.covariance", &self.covariance, 6)
    }
}

impl Validate for ContactInfo {
    fn validate(&self) -> Result<(), ValidationError> {
        all_finite64(
            "contact",
            &[self.point_x, self.point_y, self.bumper_angle, self.gap],
        )
    }
}

impl Validate for PushState {
    fn validate(&self) -> Result<(), ValidationError> {
        header(&self.header)?;
        required("robot", &self.robot)?;
        required("object", &self.object)?;
        optional(&self.contact)
    }
}

impl Validate for VelocityCommand {
    fn validate(&self) -> Result<(), ValidationError> {
        header(&self.header)?;
        finite("v", self.v)?;
        finite("omega", self.omega)
    }
}

impl Validate for Goal {
    fn validate(&self) -> Result<(), ValidationError> {
        header(&self.header)?;
        all_finite64("goal", &[self.x, self.y, self.tolerance])?;
        if self.tolerance < 0.0 {
            return Err(ValidationError::Range {
                field: "tolerance",
                detail: "negative".into(),
            });
        }
        Ok(())
    }
}

impl Validate for LaserScan {
    fn validate(&self) -> Result<(), ValidationError> {
        header(&self.header)?;
        required("sensor_pose", &self.sensor_pose)?;
        all_finite32(
            "scan geometry",
            &[
                self.angle_min,
                self.angle_max,
                self.angle_increment,
                self.range_min,
                self.range_max,
            ],
        )?;
        // Ranges may be +inf (no return) but never NaN or negative.
        if self.ranges.iter().any(|r| r.is_nan() || *r < 0.0) {
            return Err(ValidationError::NonFinite("ranges"));
        }
        if !self.ranges.is_empty() {
            let expected = self.angle_min + self.angle_increment * (self.ranges.len() as f32 - 1.0);
            if (expected - self.angle_max).abs() > 1e-3 + self.angle_increment.abs() * 1e-3 {
                return Err(ValidationError::Size(format!(
                    "{} ranges from angle_min {} by {} end at {expected}, not angle_max {}",
                    self.ranges.len(),
                    self.angle_min,
                    self.angle_increment,
                    self.angle_max
                )));
            }
        }
        Ok(())
    }
}

fn grid_geometry(
    resolution: f64,
    width: u32,
    height: u32,
    origin: &Option<Pose2D>,
    cells: usize,
) -> Result<(), ValidationError> {
    finite("resolution", resolution)?;
    if resolution <= 0.0 {
        return Err(ValidationError::Range {
            field: "resolution",
            detail: "must be positive".into(),
        });
    }
    required("origin", origin)?;
    let expected = width as u64 * height as u64;
    if cells as u64 != expected {
        return Err(ValidationError::Size(format!(
            "{cells} cells for a {width} x {height} grid"
        )));
    }
    Ok(())
}

impl Validate for Grid {
    fn validate(&self) -> Result<(), ValidationError> {
        header(&self.header)?;
        grid_geometry(
            self.resolution,
            self.width,
            self.height,
            &self.origin,
            self.cells.len(),
        )
    }
}

impl Validate for FloatGrid {
    fn validate(&self) -> Result<(), ValidationError> {
        grid_geometry(
            self.resolution,
            self.width,
            self.height,
            &self.origin,
            self.values.len(),
        )?;
        all_finite32("values", &self.values)
    }
}

impl Validate for CorridorPoint {
    fn validate(&self) -> Result<(), ValidationError> {
        all_finite64(
            "corridor point",
            &[self.x, self.y, self.heading, self.radius],
        )
    }
}

impl Validate for Corridor {
    fn validate(&self) -> Result<(), ValidationError> {
        header(&self.header)?;
        self.path.iter().try_for_each(Validate::validate)?;
        optional(&self.normalized)?;
        optional(&self.clearance)?;
        optional(&self.goal)?;
        if self.status == CorridorStatus::Ok as i32
            && (self.path.is_empty() || self.normalized.is_none())
        {
            return Err(ValidationError::Size(
                "status OK needs a path and a normalized grid".into(),
            ));
        }
        Ok(())
    }
}

impl Validate for RolloutRequest {
    fn validate(&self) -> Result<(), ValidationError> {
        header(&self.header)?;
        required("robot", &self.robot)?;
        required("object", &self.object)?;
        finite("dt", self.dt)?;
        if self.dt <= 0.0 {
            return Err(ValidationError::Range {
                field: "dt",
                detail: "must be positive".into(),
            });
        }
        if self.samples == 0 || self.horizon == 0 {
            return Err(ValidationError::Range {
                field: "samples/horizon",
                detail: "must be positive".into(),
            });
        }
        match &self.sampling {
            None => {
                let expected = self.samples as u64 * self.horizon as u64 * 2;
                if self.controls.len() as u64 != expected {
                    return Err(ValidationError::Size(format!(
                        "{} controls for K={} x T={} x 2",
                        self.controls.len(),
                        self.samples,
                        self.horizon
                    )));
                }
                all_finite32("controls", &self.controls)?;
            }
            Some(sampling) => {
                if !self.controls.is_empty() {
                    return Err(ValidationError::Size(
                        "controls and sampling exclude each other".into(),
                    ));
                }
                if sampling.nominal.len() as u64 != self.horizon as u64 * 2 {
                    return Err(ValidationError::Size(format!(
                        "{} nominal values for T={} x 2",
                        sampling.nominal.len(),
                        self.horizon
                    )));
                }
                sampling.validate()?;
            }
        }
        optional(&self.scoring)?;
        finite("budget_ms", self.budget_ms)?;
        if self.budget_ms < 0.0 {
            return Err(ValidationError::Range {
                field: "budget_ms",
                detail: format!("{} is negative (0 means no limit)", self.budget_ms),
            });
        }
        if self.client.len() > MAX_CLIENT_ID_LEN {
            return Err(ValidationError::Range {
                field: "client",
                detail: format!("{} bytes, at most {MAX_CLIENT_ID_LEN}", self.client.len()),
            });
        }
        if Precision::try_from(self.precision).is_err() {
            return Err(ValidationError::Range {
                field: "precision",
                detail: format!("unknown value {}", self.precision),
            });
        }
        match (self.substeps, &self.limits) {
            (0, None) => Ok(()),
            (1..=MAX_ROLLOUT_SUBSTEPS, Some(limits)) => limits.validate(),
            (n, Some(_)) if n > MAX_ROLLOUT_SUBSTEPS => Err(ValidationError::Range {
                field: "substeps",
                detail: format!("{n} is more than {MAX_ROLLOUT_SUBSTEPS}"),
            }),
            _ => Err(ValidationError::Range {
                field: "substeps/limits",
                detail: "substeps and limits come together (both or neither)".into(),
            }),
        }
    }
}

impl Validate for ControlSampling {
    fn validate(&self) -> Result<(), ValidationError> {
        all_finite64("sampling.nominal", &self.nominal)?;
        all_finite64(
            "sampling std and correlation",
            &[self.std_v, self.std_omega, self.correlation],
        )?;
        if self.std_v < 0.0 || self.std_omega < 0.0 || !(0.0..1.0).contains(&self.correlation) {
            return Err(ValidationError::Range {
                field: "sampling",
                detail: format!(
                    "need std >= 0 and correlation in [0, 1), got std ({}, {}), correlation {}",
                    self.std_v, self.std_omega, self.correlation
                ),
            });
        }
        required("sampling.limits", &self.limits)?;
        Ok(())
    }
}

impl Validate for ScoringRequest {
    fn validate(&self) -> Result<(), ValidationError> {
        optional(&self.context)
    }
}

impl Validate for ScoringContext {
    fn validate(&self) -> Result<(), ValidationError> {
        all_finite64(
            "scoring context",
            &[
                self.robot_length,
                self.robot_width,
                self.bumper_half_angle_deg,
                self.object_size_x,
                self.object_size_y,
                self.goal_x,
                self.goal_y,
            ],
        )?;
        if self.robot_length <= 0.0
            || self.robot_width <= 0.0
            || self.object_size_x <= 0.0
            || self.object_size_y <= 0.0
        {
            return Err(ValidationError::Range {
                field: "scoring context",
                detail: "body sizes must be positive".into(),
            });
        }
        optional(&self.corridor)
    }
}

impl Validate for ContextUpload {
    fn validate(&self) -> Result<(), ValidationError> {
        header(&self.header)?;
        required("context", &self.context)?;
        if self.client.len() > MAX_CLIENT_ID_LEN {
            return Err(ValidationError::Range {
                field: "client",
                detail: format!("{} bytes, at most {MAX_CLIENT_ID_LEN}", self.client.len()),
            });
        }
        Ok(())
    }
}

impl Validate for ContextAck {
    fn validate(&self) -> Result<(), ValidationError> {
        header(&self.header)
    }
}

/// Longest client id a rollout request may carry (a Zenoh id is 32 hex digits).
pub const MAX_CLIENT_ID_LEN: usize = 64;

/// Most RK4 substeps per step a rollout request may ask for (bounded compute: the simulator uses
/// 12, and 100 is a 1 ms substep at the 0.1 s control step).
pub const MAX_ROLLOUT_SUBSTEPS: u32 = 100;

impl Validate for RobotLimits {
    fn validate(&self) -> Result<(), ValidationError> {
        for (name, v) in [
            ("limits.v_min", self.v_min),
            ("limits.v_max", self.v_max),
            ("limits.omega_max", self.omega_max),
            ("limits.accel_max", self.accel_max),
            ("limits.alpha_max", self.alpha_max),
        ] {
            finite(name, v)?;
        }
        if self.v_min > self.v_max
            || self.omega_max < 0.0
            || self.accel_max <= 0.0
            || self.alpha_max <= 0.0
        {
            return Err(ValidationError::Range {
                field: "limits",
                detail: format!(
                    "need v_min <= v_max, omega_max >= 0 and positive accelerations, got {self:?}"
                ),
            });
        }
        Ok(())
    }
}

impl Validate for RolloutReply {
    fn validate(&self) -> Result<(), ValidationError> {
        header(&self.header)?;
        all_finite64(
            "compute_ms/queue_ms/queued_behind_ms",
            &[self.compute_ms, self.queue_ms, self.queued_behind_ms],
        )?;
        if !self.error.is_empty() || self.context_unknown {
            return Ok(());
        }
        if !self.costs.is_empty() {
            // A scored reply: one cost per sample, no arrays.
            if self.costs.len() as u64 != self.samples as u64 {
                return Err(ValidationError::Size(format!(
                    "{} costs for K={}",
                    self.costs.len(),
                    self.samples
                )));
            }
            all_finite64("costs", &self.costs)?;
            if self.best_sample >= self.samples {
                return Err(ValidationError::Range {
                    field: "best_sample",
                    detail: format!("{} of K={}", self.best_sample, self.samples),
                });
            }
            self.terms.iter().try_for_each(Validate::validate)?;
            return self.trajectories.iter().try_for_each(Validate::validate);
        }
        let expected = self.samples as u64 * self.horizon as u64 * 3;
        for (name, v) in [
            ("object_mean", &self.object_mean),
            ("object_var", &self.object_var),
        ] {
            if v.len() as u64 != expected {
                return Err(ValidationError::Size(format!(
                    "{name} has {} values for K={} x T={} x 3",
                    v.len(),
                    self.samples,
                    self.horizon
                )));
            }
            all_finite32(name, v)?;
        }
        if !self.robot.is_empty() && self.robot.len() as u64 != expected {
            return Err(ValidationError::Size(format!(
                "robot has {} values, expected {expected}",
                self.robot.len()
            )));
        }
        all_finite32("robot", &self.robot)
    }
}

impl Validate for ModelInfo {
    fn validate(&self) -> Result<(), ValidationError> {
        header(&self.header)?;
        if self.members == 0 {
            return Err(ValidationError::Range {
                field: "members",
                detail: "must be positive".into(),
            });
        }
        Ok(())
    }
}

impl Validate for Trajectory2D {
    fn validate(&self) -> Result<(), ValidationError> {
        self.robot
            .iter()
            .chain(&self.object)
            .try_for_each(Validate::validate)?;
        finite("cost", self.cost)?;
        finite("weight", self.weight)
    }
}

impl Validate for CostTermStats {
    fn validate(&self) -> Result<(), ValidationError> {
        all_finite64(
            "cost term",
            &[self.weight, self.mean, self.min, self.max, self.chosen],
        )
    }
}

impl Validate for ControllerDiagnostics {
    fn validate(&self) -> Result<(), ValidationError> {
        header(&self.header)?;
        optional(&self.chosen)?;
        self.samples.iter().try_for_each(Validate::validate)?;
        self.costs.iter().try_for_each(Validate::validate)?;
        optional(&self.command)?;
        optional(&self.goal)?;
        all_finite64(
            "diagnostics",
            &[
                self.cycle_ms,
                self.min_cost,
                self.effective_samples,
                self.v_max,
            ],
        )
    }
}

impl Validate for EpisodeEvent {
    fn validate(&self) -> Result<(), ValidationError> {
        header(&self.header)?;
        if EventKind::try_from(self.kind).is_err() {
            return Err(ValidationError::Range {
                field: "kind",
                detail: format!("unknown event kind {}", self.kind),
            });
        }
        optional(&self.robot)?;
        optional(&self.object)
    }
}

impl Validate for ResetRequest {
    fn validate(&self) -> Result<(), ValidationError> {
        header(&self.header)?;
        if self.has_start {
            required("robot", &self.robot)?;
            required("object", &self.object)?;
        }
        Ok(())
    }
}

impl Validate for ResetReply {
    fn validate(&self) -> Result<(), ValidationError> {
        header(&self.header)?;
        if self.error.is_empty() {
            required("state", &self.state)?;
        }
        Ok(())
    }
}

impl Validate for BodyPose {
    fn validate(&self) -> Result<(), ValidationError> {
        header(&self.header)?;
        all_finite64(
            "pose",
            &[self.x, self.y, self.z, self.qx, self.qy, self.qz, self.qw],
        )?;
        let n2 = self.qx * self.qx + self.qy * self.qy + self.qz * self.qz + self.qw * self.qw;
        if (n2 - 1.0).abs() > 1e-3 {
            return Err(ValidationError::Range {
                field: "q",
                detail: format!("quaternion norm² {n2}, expected 1"),
            });
        }
        Ok(())
    }
}

impl Validate for BodyState {
    fn validate(&self) -> Result<(), ValidationError> {
        all_finite64(
            "body",
            &[
                self.x, self.y, self.theta, self.vx, self.vy, self.omega, self.age,
            ],
        )?;
        covariance("body.covariance", &self.covariance, 6)
    }
}

impl Validate for MocapFrame {
    fn validate(&self) -> Result<(), ValidationError> {
        header(&self.header)?;
        finite("system_latency", self.system_latency)?;
        self.bodies.iter().try_for_each(Validate::validate)
    }
}
