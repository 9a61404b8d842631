//! The twin file: every imperfection of the lab's hardware stand-ins as data, each default with
//! where its number comes from. `pushctl twin ... --config FILE` reads it (TOML, every field
//! optional); `[motive]` is the OptiTrack stand-in, `[base]` the Husky A200's.

use serde::{Deserialize, Serialize};
use std::path::Path;
use thiserror::Error;

/// A twin file that cannot be used.
#[derive(Debug, Error)]
pub enum TwinConfigError {
    /// Unreadable file.
    #[error("cannot read {path}: {source}")]
    Io {
        /// File.
        path: String,
        /// Cause.
        source: std::io::Error,
    },
    /// Not TOML of these settings.
    #[error("{path}: {detail}")]
    Parse {
        /// File.
        path: String,
        /// What is wrong.
        detail: String,
    },
    /// A value out of range.
    #[error("invalid twin settings: {0}")]
    Invalid(String),
}

/// Which rigid body a span of occlusion hides.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Body {
    /// The robot (`husky`).
    Robot,
    /// The pushed object (`box`).
    Object,
}

/// A span in which Motive does not track a body (its frames carry it with the tracking flag
/// clear, as Motive streams a rigid body it lost).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Occlusion {
    /// The hidden body.
    pub body: Body,
    /// Start, s after the world's episode began (its first frame; a reset starts it over).
    pub start_s: f64,
    /// Length, s.
    pub duration_s: f64,
}

/// The OptiTrack Motive stand-in's imperfections.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MotiveConfig {
    /// Rigid-body position noise σ per axis, m. OptiTrack quotes ±0.2 mm positional accuracy for
    /// its Prime cameras in a calibrated volume; markers on a moving robot and a box in a lab
    /// room do worse, so 0.5 mm (the project's mocap benchmark uses the same).
    pub position_sigma_m: f64,
    /// Heading noise σ, degrees: 0.2° (the mocap benchmark's; a rigid body of markers 0.3 m
    /// apart with 0.5 mm noise each turns by about 0.1°).
    pub yaw_sigma_deg: f64,
    /// Camera latency, mid-exposure to the frame leaving Motive, s: OptiTrack's docs give 5.56 ms
    /// for PrimeX 41 cameras at 20–180 Hz.
    pub latency_s: f64,
    /// Jitter on the latency, s (σ, never below zero): 0.5 ms, the host's scheduling.
    pub latency_jitter_s: f64,
    /// Fraction of frames lost on the network (UDP, no retransmission): 0.2 %.
    pub drop_rate: f64,
    /// Offset of Motive's clock against the lab machine's, s: two machines are never in step;
    /// the frames' timestamps are Motive's (the client must not mix them with its own clock).
    pub clock_offset_s: f64,
    /// Spans in which a body is not tracked.
    pub occlusions: Vec<Occlusion>,
    /// The stream stops at this time after the episode began, s (a fault: Motive closed or the
    /// cable pulled; until the next episode); none by default.
    pub stop_after_s: Option<f64>,
    /// NatNet version streamed.
    pub natnet_version: String,
    /// Seed of the noise.
    pub seed: u64,
}

impl Default for MotiveConfig {
    fn default() -> Self {
        MotiveConfig {
            position_sigma_m: 0.0005,
            yaw_sigma_deg: 0.2,
            latency_s: 0.00556,
            latency_jitter_s: 0.0005,
            drop_rate: 0.002,
            clock_offset_s: 3600.0,
            occlusions: Vec::new(),
            stop_after_s: None,
            natnet_version: "4.1".into(),
            seed: 7,
        }
    }
}

/// The Husky A200 stand-in's velocity loop and sensors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BaseConfig {
    /// Rate of the platform's controller, Hz: husky_control's control.yaml publishes at 50 Hz.
    pub rate_hz: f64,
    /// Command to motion, s: the time a command spends in the ROS graph, the controller manager
    /// and the motor drivers before the wheels act on it. Clearpath publishes no figure; 40 ms
    /// (two 50 Hz controller periods) is assumed.
    pub delay_s: f64,
    /// First-order response of the wheels' velocity loop, s. Not published either; 0.1 s is
    /// assumed (the wheels of a 50 kg platform reach a new speed in a few tenths of a second).
    pub time_constant_s: f64,
    /// Linear acceleration limit of the controller, m/s²: 3.0, husky_control's control.yaml's
    /// linear.x max_acceleration as we remember it (not re-checked against the file: set your
    /// robot's).
    pub accel_max: f64,
    /// Angular acceleration limit, rad/s²: 6.0, its angular.z max_acceleration, likewise from
    /// memory.
    pub alpha_max: f64,
    /// The platform stops when no command came for this long, s: control.yaml's
    /// cmd_vel_timeout 0.25.
    pub watchdog_s: f64,
    /// Wheel odometry's scale error on the distance driven (slip, tyre radius): 2 %.
    pub odom_scale_error: f64,
    /// Wheel odometry's yaw-rate bias, rad/s: skid steering drifts in turns; 0.01 rad/s.
    pub odom_yaw_bias: f64,
    /// The e-stop is pressed at this time after the base started, s (a fault; none by default).
    pub estop_after_s: Option<f64>,
}

impl Default for BaseConfig {
    fn default() -> Self {
        BaseConfig {
            rate_hz: 50.0,
            delay_s: 0.04,
            time_constant_s: 0.1,
            accel_max: 3.0,
            alpha_max: 6.0,
            watchdog_s: 0.25,
            odom_scale_error: 0.02,
            odom_yaw_bias: 0.01,
            estop_after_s: None,
        }
    }
}

/// The whole twin file.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TwinConfig {
    /// The OptiTrack stand-in.
    pub motive: MotiveConfig,
    /// The Husky A200 stand-in.
    pub base: BaseConfig,
}

fn positive(what: &str, v: f64) -> Result<(), TwinConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(TwinConfigError::Invalid(format!(
            "{what} must be > 0, got {v}"
        )))
    }
}

fn non_negative(what: &str, v: f64) -> Result<(), TwinConfigError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(TwinConfigError::Invalid(format!(
            "{what} must be ≥ 0, got {v}"
        )))
    }
}

impl TwinConfig {
    /// Reads and checks a twin file; `None`: the defaults.
    pub fn load(path: Option<&Path>) -> Result<Self, TwinConfigError> {
        let Some(path) = path else {
            return Ok(TwinConfig::default());
        };
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| TwinConfigError::Io {
            path: p.clone(),
            source,
        })?;
        let c: TwinConfig = toml::from_str(&text).map_err(|e| TwinConfigError::Parse {
            path: p,
            detail: e.to_string(),
        })?;
        c.validate()?;
        Ok(c)
    }

    /// Checks every number.
    pub fn validate(&self) -> Result<(), TwinConfigError> {
        let m = &self.motive;
        non_negative("motive.position_sigma_m", m.position_sigma_m)?;
        non_negative("motive.yaw_sigma_deg", m.yaw_sigma_deg)?;
        non_negative("motive.latency_s", m.latency_s)?;
        non_negative("motive.latency_jitter_s", m.latency_jitter_s)?;
        if !(0.0..1.0).contains(&m.drop_rate) {
            return Err(TwinConfigError::Invalid(format!(
                "motive.drop_rate must be in [0, 1), got {}",
                m.drop_rate
            )));
        }
        if !m.clock_offset_s.is_finite() {
            return Err(TwinConfigError::Invalid(
                "motive.clock_offset_s must be finite".into(),
            ));
        }
        for o in &m.occlusions {
            non_negative("motive.occlusions.start_s", o.start_s)?;
            non_negative("motive.occlusions.duration_s", o.duration_s)?;
        }
        if let Some(s) = m.stop_after_s {
            non_negative("motive.stop_after_s", s)?;
        }
        m.natnet_version
            .parse::<push_mocap::natnet::Version>()
            .map_err(|e| TwinConfigError::Invalid(format!("motive.natnet_version: {e}")))?;
        let b = &self.base;
        positive("base.rate_hz", b.rate_hz)?;
        non_negative("base.delay_s", b.delay_s)?;
        non_negative("base.time_constant_s", b.time_constant_s)?;
        positive("base.accel_max", b.accel_max)?;
        positive("base.alpha_max", b.alpha_max)?;
        positive("base.watchdog_s", b.watchdog_s)?;
        if !(b.odom_scale_error.is_finite() && b.odom_scale_error.abs() < 0.5) {
            return Err(TwinConfigError::Invalid(
                "base.odom_scale_error must be within ±0.5".into(),
            ));
        }
        if !b.odom_yaw_bias.is_finite() {
            return Err(TwinConfigError::Invalid(
                "base.odom_yaw_bias must be finite".into(),
            ));
        }
        if let Some(s) = b.estop_after_s {
            non_negative("base.estop_after_s", s)?;
        }
        Ok(())
    }

    /// The twin with every imperfection off: no noise, latency, drops, clock offset or
    /// occlusion; the base answers at once and exactly; its odometry does not drift.
    pub fn ideal() -> Self {
        TwinConfig {
            motive: MotiveConfig {
                position_sigma_m: 0.0,
                yaw_sigma_deg: 0.0,
                latency_s: 0.0,
                latency_jitter_s: 0.0,
                drop_rate: 0.0,
                clock_offset_s: 0.0,
                ..MotiveConfig::default()
            },
            base: BaseConfig {
                delay_s: 0.0,
                time_constant_s: 0.0,
                accel_max: 1e3,
                alpha_max: 1e3,
                odom_scale_error: 0.0,
                odom_yaw_bias: 0.0,
                ..BaseConfig::default()
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_sets_what_it_names_and_keeps_the_rest() {
        let c: TwinConfig = toml::from_str(
            "[motive]\nlatency_s = 0.01\nocclusions = [{ body = \"object\", start_s = 2.0, duration_s = 0.5 }]\n[base]\ndelay_s = 0.1\n",
        )
        .unwrap();
        c.validate().unwrap();
        assert_eq!(c.motive.latency_s, 0.01);
        assert_eq!(c.motive.occlusions[0].body, Body::Object);
        assert_eq!(c.base.delay_s, 0.1);
        assert_eq!(c.base.watchdog_s, BaseConfig::default().watchdog_s);
        assert!(toml::from_str::<TwinConfig>("[motive]\nlatncy_s = 0.01").is_err());
    }

    #[test]
    fn bad_numbers_are_refused_with_their_name() {
        for (text, name) in [
            ("[motive]\ndrop_rate = 1.0", "drop_rate"),
            ("[motive]\nlatency_s = -0.1", "latency_s"),
            ("[motive]\nnatnet_version = \"x\"", "natnet_version"),
            ("[base]\nrate_hz = 0.0", "rate_hz"),
            ("[base]\nwatchdog_s = nan", "watchdog_s"),
        ] {
            let c: TwinConfig = toml::from_str(text).unwrap();
            let e = c.validate().unwrap_err().to_string();
            assert!(e.contains(name), "{text}: {e}");
        }
        TwinConfig::ideal().validate().unwrap();
    }

    #[test]
    fn the_shipped_ideal_twin_file_is_the_ideal_twin() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("settings/twin-ideal.toml");
        assert_eq!(TwinConfig::load(Some(&path)).unwrap(), TwinConfig::ideal());
    }
}
