//! The one place that writes Zenoh key expressions. Nothing else builds a key by hand.
//!
//! Robot streams live under `push/<robot>/<stream>`, the inference queryable under
//! `push/model/<model>/rollout`, liveliness tokens under `push/<robot>/alive/<service>/<session>`.

use thiserror::Error;

/// Root of every key of the stack.
pub const ROOT: &str = "push";

/// Default robot name.
pub const DEFAULT_ROBOT: &str = "husky0";

/// A robot's streams.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Stream {
    /// Robot + object state (`PushState`).
    State,
    /// Velocity commands (`VelocityCommand`).
    CmdVel,
    /// LiDAR scans (`LaserScan`).
    Scan,
    /// Pushing corridor (`Corridor`).
    Corridor,
    /// Goal for the object (`Goal`).
    Goal,
    /// Controller diagnostics (`ControllerDiagnostics`).
    MppiDiag,
    /// Episode events (`EpisodeEvent`).
    Events,
    /// Simulator reset queryable (`ResetRequest` -> `ResetReply`).
    SimReset,
    /// Rigid-body poses from a generic pose source, input of the mocap service (`BodyPose`).
    MocapPose,
    /// Every filtered mocap body at the mocap rate (`MocapFrame`).
    MocapBodies,
    /// Robot + object state at the full mocap rate (`PushState`; `State` carries it decimated).
    MocapState,
    /// Wheel odometry of the real robot, from the ROS 2 bridge (`RobotState`, odom frame).
    Odom,
}

impl Stream {
    /// Every stream, for tools that list them.
    pub const ALL: [Stream; 12] = [
        Stream::State,
        Stream::CmdVel,
        Stream::Scan,
        Stream::Corridor,
        Stream::Goal,
        Stream::MppiDiag,
        Stream::Events,
        Stream::SimReset,
        Stream::MocapPose,
        Stream::MocapBodies,
        Stream::MocapState,
        Stream::Odom,
    ];

    /// The suffix after `push/<robot>/`.
    pub fn suffix(self) -> &'static str {
        match self {
            Stream::State => "state",
            Stream::CmdVel => "cmd_vel",
            Stream::Scan => "scan",
            Stream::Corridor => "corridor",
            Stream::Goal => "goal",
            Stream::MppiDiag => "mppi/diag",
            Stream::Events => "events",
            Stream::SimReset => "sim/reset",
            Stream::MocapPose => "mocap/pose",
            Stream::MocapBodies => "mocap/bodies",
            Stream::MocapState => "mocap/state",
            Stream::Odom => "odom",
        }
    }

    /// Fully qualified protobuf type carried on the stream.
    pub fn message_type(self) -> &'static str {
        match self {
            Stream::State => "push.v1.PushState",
            Stream::CmdVel => "push.v1.VelocityCommand",
            Stream::Scan => "push.v1.LaserScan",
            Stream::Corridor => "push.v1.Corridor",
            Stream::Goal => "push.v1.Goal",
            Stream::MppiDiag => "push.v1.ControllerDiagnostics",
            Stream::Events => "push.v1.EpisodeEvent",
            Stream::SimReset => "push.v1.ResetRequest",
            Stream::MocapPose => "push.v1.BodyPose",
            Stream::MocapBodies => "push.v1.MocapFrame",
            Stream::MocapState => "push.v1.PushState",
            Stream::Odom => "push.v1.RobotState",
        }
    }
}

/// A name that cannot be one chunk of a key expression.
#[derive(Debug, Error, PartialEq, Eq)]
#[error(
    "invalid {what} name {name:?}: use letters, digits, '_' or '-' (no '/', '*', '$', '?', '#')"
)]
pub struct InvalidName {
    /// "robot", "service" or "model".
    pub what: &'static str,
    /// The rejected name.
    pub name: String,
}

/// Checks that `name` is a single, non-wildcard key chunk.
pub fn check_name(what: &'static str, name: &str) -> Result<(), InvalidName> {
    let ok = !name.is_empty()
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-' || c == '.');
    if ok {
        Ok(())
    } else {
        Err(InvalidName {
            what,
            name: name.to_string(),
        })
    }
}

/// `push/<robot>`
pub fn robot_prefix(robot: &str) -> String {
    format!("{ROOT}/{robot}")
}

/// `push/<robot>/**`: everything a robot publishes (the logger's default).
pub fn robot_all(robot: &str) -> String {
    format!("{ROOT}/{robot}/**")
}

/// `push/<robot>/<stream>`
pub fn stream(robot: &str, stream: Stream) -> String {
    format!("{ROOT}/{robot}/{}", stream.suffix())
}

/// `push/<robot>/alive/<service>/*`: the liveliness tokens of a service, one per session that
/// runs it (subscribe to this; [`alive_token`] is the one a session declares).
pub fn alive(robot: &str, service: &str) -> String {
    format!("{ROOT}/{robot}/alive/{service}/*")
}

/// `push/<robot>/alive/<service>/<session>`: the liveliness token a running service declares,
/// `session` its Zenoh id (so that a consumer can tell two sessions of one name apart and follow
/// the one it trusts).
pub fn alive_token(robot: &str, service: &str, session: &str) -> String {
    format!("{ROOT}/{robot}/alive/{service}/{session}")
}

/// `push/*/alive/**`: every liveliness token of every robot.
pub fn alive_all() -> String {
    format!("{ROOT}/*/alive/**")
}

/// `push/**`: every key of the stack.
pub fn everything() -> String {
    format!("{ROOT}/**")
}

/// `push/model/<model>/rollout`: the inference queryable.
pub fn model_rollout(model: &str) -> String {
    format!("{ROOT}/model/{model}/rollout")
}

/// `push/model/<model>/context`: scoring contexts sent ahead of the queries that use them.
pub fn model_context(model: &str) -> String {
    format!("{ROOT}/model/{model}/context")
}

/// `push/model/<model>/info`: the model description queryable.
pub fn model_info(model: &str) -> String {
    format!("{ROOT}/model/{model}/info")
}

/// Every key a model server serves for `model` (and a controller queries): rollouts, contexts,
/// the description. The secure mesh's policy is built from this list, so a queryable added here
/// is allowed there.
pub fn model_keys(model: &str) -> [String; 3] {
    [
        model_rollout(model),
        model_context(model),
        model_info(model),
    ]
}

/// Parses a liveliness key `push/<robot>/alive/<service>[/<session>]` into `(robot, service)`.
pub fn parse_alive(key: &str) -> Option<(&str, &str)> {
    parse_alive_token(key).map(|(r, s, _)| (r, s))
}

/// Parses a liveliness key `push/<robot>/alive/<service>[/<session>]` into
/// `(robot, service, session)`.
pub fn parse_alive_token(key: &str) -> Option<(&str, &str, Option<&str>)> {
    let rest = key.strip_prefix(ROOT)?.strip_prefix('/')?;
    let (robot, rest) = rest.split_once('/')?;
    let rest = rest.strip_prefix("alive/")?;
    let (service, session) = match rest.split_once('/') {
        Some((s, z)) if !z.is_empty() && !z.contains('/') => (s, Some(z)),
        Some(_) => return None,
        None => (rest, None),
    };
    if robot.is_empty() || service.is_empty() {
        return None;
    }
    Some((robot, service, session))
}

/// The stream a key belongs to, if it is one of a robot's streams.
pub fn parse_stream(key: &str) -> Option<(&str, Stream)> {
    let rest = key.strip_prefix(ROOT)?.strip_prefix('/')?;
    let (robot, suffix) = rest.split_once('/')?;
    Stream::ALL
        .iter()
        .find(|s| s.suffix() == suffix)
        .map(|s| (robot, *s))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_follow_the_design() {
        assert_eq!(stream("husky0", Stream::State), "push/husky0/state");
        assert_eq!(stream("husky0", Stream::CmdVel), "push/husky0/cmd_vel");
        assert_eq!(stream("husky0", Stream::MppiDiag), "push/husky0/mppi/diag");
        assert_eq!(alive("husky0", "sim"), "push/husky0/alive/sim/*");
        assert_eq!(
            alive_token("husky0", "sim", "a1b2"),
            "push/husky0/alive/sim/a1b2"
        );
        assert_eq!(model_rollout("box"), "push/model/box/rollout");
        assert_eq!(model_context("box"), "push/model/box/context");
    }

    #[test]
    fn parse_round_trips() {
        assert_eq!(
            parse_alive("push/husky0/alive/sim"),
            Some(("husky0", "sim"))
        );
        assert_eq!(parse_alive("push/husky0/state"), None);
        assert_eq!(
            parse_alive_token("push/husky0/alive/mppi/a1b2"),
            Some(("husky0", "mppi", Some("a1b2")))
        );
        assert_eq!(
            parse_alive("push/husky0/alive/mppi/a1b2"),
            Some(("husky0", "mppi"))
        );
        assert_eq!(parse_alive_token("push/husky0/alive/mppi/a/b"), None);
        for s in Stream::ALL {
            assert_eq!(parse_stream(&stream("r1", s)), Some(("r1", s)));
        }
    }

    #[test]
    fn names_are_checked() {
        assert!(check_name("robot", "husky0").is_ok());
        for bad in ["", "a/b", "*", "a*", "$x", "a b"] {
            assert!(check_name("robot", bad).is_err(), "{bad}");
        }
    }
}
