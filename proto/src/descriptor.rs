//! The FileDescriptorSet of `push.proto`, as the MCAP `protobuf` schema encoding wants it.

use prost::Message;

/// Serialized `google.protobuf.FileDescriptorSet` of the whole package (with its imports).
pub const FILE_DESCRIPTOR_SET: &[u8] =
    include_bytes!(concat!(env!("OUT_DIR"), "/push_descriptor.bin"));

/// The protobuf package every message lives in.
pub const PACKAGE: &str = "push.v1";

/// A message type that has a fully qualified protobuf name in [`PACKAGE`].
pub trait Named {
    /// Fully qualified name, e.g. `push.v1.PushState`.
    const FULL_NAME: &'static str;
}

macro_rules! named {
    ($($t:ident),* $(,)?) => {
        $(impl Named for crate::msg::$t { const FULL_NAME: &'static str = concat!("push.v1.", stringify!($t)); })*
        /// Every top-level message name of the package, for tools that list or decode by name.
        pub const MESSAGE_NAMES: &[&str] = &[$(concat!("push.v1.", stringify!($t))),*];
    };
}

named!(
    Header,
    Pose2D,
    RobotState,
    ObjectState,
    ContactInfo,
    PushState,
    VelocityCommand,
    Goal,
    LaserScan,
    Grid,
    FloatGrid,
    CorridorPoint,
    Corridor,
    RolloutRequest,
    RobotLimits,
    ControlSampling,
    ScoringRequest,
    ScoringContext,
    ContextUpload,
    ContextAck,
    RolloutReply,
    ModelInfo,
    Trajectory2D,
    CostTermStats,
    ControllerDiagnostics,
    EpisodeEvent,
    ResetRequest,
    ResetReply,
    BodyPose,
    BodyState,
    MocapFrame,
);

/// Decodes the embedded descriptor set.
pub fn file_descriptor_set() -> Result<prost_types::FileDescriptorSet, prost::DecodeError> {
    prost_types::FileDescriptorSet::decode(FILE_DESCRIPTOR_SET)
}
