//! The service's logic without I/O: datagrams (or poses from another source) in, filtered body
//! states and the robot + object `PushState` out. The UDP client, the replay and the benchmark all
//! feed this one struct.

use crate::config::MocapConfig;
use crate::natnet::{self, FrameOfData, NatNetError, Packet, Version};
use crate::tracker::{BodyTracker, Estimate, FilterConfig};
use push_models::dataset::ContactFilter;
use push_models::{ObjectState, Pose2, RobotState};
use push_proto::msg;
use std::collections::BTreeMap;

/// What a body is to the stack.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// The robot.
    Robot,
    /// The pushed box.
    Object,
    /// Anything else Motive tracks.
    Other,
}

#[derive(Debug, Clone)]
struct Track {
    id: i32,
    role: Role,
    yaw_offset: f64,
    tracker: BodyTracker,
    last: Option<Estimate>,
    /// The frame count this track was last stepped at.
    stepped: u64,
}

/// Counters of the ingest.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct IngestStats {
    /// Frames of data processed.
    pub frames: u64,
    /// Datagrams dropped as malformed.
    pub parse_errors: u64,
    /// Poses from the generic source processed.
    pub poses: u64,
    /// Times the mocap clock jumped back (Motive restarted) and every filter started again.
    pub clock_resets: u64,
}

/// The result of one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Output {
    /// Filter time of the frame, s (mocap clock).
    pub t: f64,
    /// Every tracked body.
    pub bodies: msg::MocapFrame,
    /// Robot and box, when both are tracked and valid.
    pub state: Option<msg::PushState>,
    /// The frame says Motive's set of tracked models changed (ask for the definitions again).
    pub models_changed: bool,
}

/// What a datagram was.
#[derive(Debug, Clone, PartialEq)]
#[allow(clippy::large_enum_variant)] // one per datagram, handed straight to the publisher
pub enum Handled {
    /// A frame of data, filtered.
    Frame(Output),
    /// The server's description (the version and clock are applied).
    ServerInfo,
    /// Model definitions (the names are applied).
    ModelDef,
    /// Anything else (text, requests).
    Other,
}

impl Handled {
    /// The frame's output, if it was one.
    pub fn into_output(self) -> Option<Output> {
        match self {
            Handled::Frame(o) => Some(o),
            _ => None,
        }
    }
}

/// Datagrams or poses in, states out.
#[derive(Debug, Clone)]
pub struct Ingest {
    cfg: MocapConfig,
    version: Version,
    clock_hz: u64,
    names: BTreeMap<i32, String>,
    tracks: BTreeMap<String, Track>,
    last_t: f64,
    seq: u64,
    contact: ContactFilter,
    /// Counters.
    pub stats: IngestStats,
}

fn key_of(id: i32, name: Option<&str>) -> String {
    name.map_or_else(|| format!("id{id}"), str::to_string)
}

/// What the settings make of a rigid body: its role, yaw offset and filter.
fn role_of(cfg: &MocapConfig, id: i32, name: Option<&str>) -> (Role, f64, FilterConfig) {
    if cfg.robot.matches(id, name) {
        (Role::Robot, cfg.robot.yaw_offset, cfg.robot_filter())
    } else if cfg.object.matches(id, name) {
        (Role::Object, cfg.object.yaw_offset, cfg.object_filter())
    } else {
        (Role::Other, 0.0, cfg.filter)
    }
}

/// The track of a body, created on first sight. Named bodies are looked up without allocating
/// (this runs for every body of every frame).
fn track_of<'a>(
    tracks: &'a mut BTreeMap<String, Track>,
    cfg: &MocapConfig,
    id: i32,
    name: Option<&str>,
) -> Option<&'a mut Track> {
    let unnamed;
    let key = match name {
        Some(n) => n,
        None => {
            unnamed = format!("id{id}");
            unnamed.as_str()
        }
    };
    if !tracks.contains_key(key) {
        let (role, yaw_offset, filter) = role_of(cfg, id, name);
        tracks.insert(
            key.to_string(),
            Track {
                id,
                role,
                yaw_offset,
                tracker: BodyTracker::new(filter),
                last: None,
                stepped: 0,
            },
        );
    }
    tracks.get_mut(key)
}

/// A matrix's entries row by row (nalgebra stores columns).
fn row_major<const R: usize, const C: usize>(m: &nalgebra::SMatrix<f64, R, C>) -> Vec<f64> {
    m.transpose().iter().copied().collect()
}

/// The wire form of one body's estimate.
pub fn body_state_msg(name: &str, id: i32, e: &Estimate) -> msg::BodyState {
    msg::BodyState {
        name: name.to_string(),
        id,
        x: e.x[0],
        y: e.x[1],
        theta: e.x[2],
        vx: e.x[3],
        vy: e.x[4],
        omega: e.x[5],
        covariance: row_major(&e.p),
        valid: e.valid,
        age: e.age,
    }
}

/// The robot's wire state from its estimate: forward speed, yaw rate, 5 × 5 covariance.
pub fn robot_state_msg(e: &Estimate, header: msg::Header) -> msg::RobotState {
    let j = e.unicycle_jacobian();
    let c = j * e.p * j.transpose();
    msg::RobotState {
        header: Some(header),
        x: e.x[0],
        y: e.x[1],
        theta: e.x[2],
        v: e.forward_speed(),
        omega: e.x[5],
        covariance: row_major(&c),
    }
}

/// The box's wire state from its estimate.
pub fn object_state_msg(e: &Estimate, header: msg::Header) -> msg::ObjectState {
    msg::ObjectState {
        header: Some(header),
        x: e.x[0],
        y: e.x[1],
        theta: e.x[2],
        vx: e.x[3],
        vy: e.x[4],
        omega: e.x[5],
        covariance: row_major(&e.p),
    }
}

impl Ingest {
    /// A fresh ingest; the NatNet version is the configured one until the server says otherwise.
    pub fn new(cfg: MocapConfig) -> Result<Self, crate::config::ConfigError> {
        cfg.validate()?;
        let version = cfg.version()?;
        Ok(Ingest {
            cfg,
            version,
            clock_hz: 0,
            names: BTreeMap::new(),
            tracks: BTreeMap::new(),
            last_t: f64::NEG_INFINITY,
            seq: 0,
            contact: ContactFilter::default(),
            stats: IngestStats::default(),
        })
    }

    /// The NatNet version datagrams are parsed with.
    pub fn version(&self) -> Version {
        self.version
    }

    /// The settings.
    pub fn config(&self) -> &MocapConfig {
        &self.cfg
    }

    /// Names known from the model definitions, by streaming id.
    pub fn names(&self) -> &BTreeMap<i32, String> {
        &self.names
    }

    /// Applies model definitions: names for ids; tracks known only by id take their name.
    pub fn set_model_def(&mut self, def: &natnet::ModelDef) {
        for rb in def.rigid_bodies() {
            self.names.insert(rb.id, rb.name.clone());
            if let Some(mut t) = self.tracks.remove(&key_of(rb.id, None)) {
                let (role, yaw_offset, _) = role_of(&self.cfg, rb.id, Some(&rb.name));
                t.role = role;
                t.yaw_offset = yaw_offset;
                self.tracks.insert(rb.name.clone(), t);
            }
        }
    }

    /// Applies a server description: the streamed version and the clock rate.
    pub fn set_server_info(&mut self, info: &natnet::ServerInfo) -> Result<(), NatNetError> {
        self.version = info.version().check()?;
        self.clock_hz = info.connection.map_or(0, |c| c.clock_hz);
        Ok(())
    }

    /// Handles one datagram received at `recv_ns` (Unix ns). Frames are filtered; server info and
    /// model definitions update the ingest; a malformed datagram is counted and returned as the
    /// error (nothing else changes).
    pub fn on_datagram(&mut self, bytes: &[u8], recv_ns: u64) -> Result<Handled, NatNetError> {
        let packet = natnet::parse_packet(bytes, self.version)
            .inspect_err(|_| self.stats.parse_errors += 1)?;
        Ok(match packet {
            Packet::Frame(f) => Handled::Frame(self.on_frame(&f, recv_ns)),
            Packet::ServerInfo(info) => {
                self.set_server_info(&info)
                    .inspect_err(|_| self.stats.parse_errors += 1)?;
                Handled::ServerInfo
            }
            Packet::ModelDef(d) => {
                self.set_model_def(&d);
                Handled::ModelDef
            }
            Packet::Text(_, text) => {
                tracing::info!(%text, "NatNet server says");
                Handled::Other
            }
            Packet::Request(..) | Packet::Unrecognized => Handled::Other,
        })
    }

    /// Starts every filter again when the mocap clock jumps back (Motive restarted).
    fn check_clock(&mut self, t: f64) {
        if t < self.last_t - 1.0 {
            self.stats.clock_resets += 1;
            for tr in self.tracks.values_mut() {
                tr.tracker = BodyTracker::new(*tr.tracker.config());
                tr.last = None;
            }
        }
        self.last_t = t;
    }

    /// One frame of data.
    pub fn on_frame(&mut self, f: &FrameOfData, recv_ns: u64) -> Output {
        self.stats.frames += 1;
        let t = if f.timestamp.is_finite() && f.timestamp > 0.0 {
            f.timestamp
        } else {
            recv_ns as f64 * 1e-9
        };
        self.check_clock(t);
        let frames = self.cfg.frames;
        let step = self.stats.frames;
        for rb in &f.rigid_bodies {
            let name = self.names.get(&rb.id).map(String::as_str);
            let Some(track) = track_of(&mut self.tracks, &self.cfg, rb.id, name) else {
                continue;
            };
            let pose = rb
                .tracking_valid()
                .then(|| {
                    frames.planar_pose(
                        rb.position.map(f64::from),
                        rb.orientation.map(f64::from),
                        track.yaw_offset,
                    )
                })
                .flatten();
            track.last = track.tracker.step(t, pose);
            track.stepped = step;
        }
        // Bodies not in this frame are missing in it.
        for tr in self.tracks.values_mut().filter(|tr| tr.stepped != step) {
            tr.last = tr.tracker.step(t, None);
            tr.stepped = step;
        }
        let latency = f.system_latency(self.clock_hz).unwrap_or(0.0);
        let stamp = recv_ns.saturating_sub((latency * 1e9) as u64);
        let mut out = self.output(t, f.frame_number as i64, latency, stamp);
        out.models_changed = f.tracked_models_changed();
        out
    }

    /// A pose from the generic source (mocap frame, mapped like a NatNet pose).
    pub fn on_pose(&mut self, p: &msg::BodyPose, recv_ns: u64) -> Output {
        self.stats.poses += 1;
        let stamp =
            p.header.as_ref().map_or(
                recv_ns,
                |h| if h.stamp_ns > 0 { h.stamp_ns } else { recv_ns },
            );
        let t = stamp as f64 * 1e-9;
        self.check_clock(t);
        let frames = self.cfg.frames;
        let id = self
            .names
            .iter()
            .find(|(_, n)| **n == p.name)
            .map_or(-1, |(id, _)| *id);
        if let Some(track) = track_of(&mut self.tracks, &self.cfg, id, Some(&p.name)) {
            let pose = p
                .tracking_valid
                .then(|| {
                    frames.planar_pose([p.x, p.y, p.z], [p.qx, p.qy, p.qz, p.qw], track.yaw_offset)
                })
                .flatten();
            track.last = track.tracker.step(t, pose);
        }
        self.output(t, self.stats.poses as i64, 0.0, stamp)
    }

    /// Planar world poses of robot and box (a replayed log of the stack's own states).
    pub fn on_planar(
        &mut self,
        t: f64,
        robot: Option<Pose2>,
        object: Option<Pose2>,
        stamp_ns: u64,
    ) -> Output {
        self.stats.frames += 1;
        self.check_clock(t);
        let (rid, oid) = (
            self.cfg.robot.id.unwrap_or(-1),
            self.cfg.object.id.unwrap_or(-2),
        );
        for (id, name, pose) in [
            (rid, self.cfg.robot.name.as_deref(), robot),
            (oid, self.cfg.object.name.as_deref(), object),
        ] {
            if let Some(track) = track_of(&mut self.tracks, &self.cfg, id, name) {
                track.last = track.tracker.step(t, pose);
            }
        }
        self.output(t, self.stats.frames as i64, 0.0, stamp_ns)
    }

    fn estimate_of(&self, role: Role) -> Option<&Estimate> {
        self.tracks
            .values()
            .find(|t| t.role == role)
            .and_then(|t| t.last.as_ref())
            .filter(|e| e.valid)
    }

    fn output(&mut self, t: f64, frame_number: i64, latency: f64, stamp_ns: u64) -> Output {
        let header = msg::Header {
            stamp_ns,
            seq: self.seq,
            frame_id: "world".into(),
        };
        self.seq += 1;
        let outliers = self.outliers();
        let bodies = msg::MocapFrame {
            header: Some(header.clone()),
            frame_number,
            system_latency: latency,
            bodies: self
                .tracks
                .iter()
                .filter_map(|(k, t)| t.last.as_ref().map(|e| body_state_msg(k, t.id, e)))
                .collect(),
            parse_errors: self.stats.parse_errors,
            outliers,
        };
        let state = match (
            self.estimate_of(Role::Robot),
            self.estimate_of(Role::Object),
        ) {
            (Some(r), Some(o)) => {
                let robot = robot_state_msg(r, header.clone());
                let object = object_state_msg(o, header.clone());
                let rs = RobotState {
                    pose: r.pose(),
                    v: robot.v,
                    omega: robot.omega,
                };
                let os = ObjectState {
                    pose: o.pose(),
                    vx: o.x[3],
                    vy: o.x[4],
                    omega: o.x[5],
                };
                let in_contact = self.contact.in_contact(&rs, &os);
                let rel = rs.pose.inverse_transform_point(os.pose.position());
                let contact = msg::ContactInfo {
                    in_contact,
                    point_x: 0.0,
                    point_y: 0.0,
                    bumper_angle: if in_contact { rel.y.atan2(rel.x) } else { 0.0 },
                    mode: String::new(),
                    gap: 0.0,
                };
                Some(msg::PushState {
                    header: Some(header),
                    robot: Some(robot),
                    object: Some(object),
                    contact: Some(contact),
                    episode: 0,
                })
            }
            _ => None,
        };
        Output {
            t,
            bodies,
            state,
            models_changed: false,
        }
    }

    /// Outliers rejected over all bodies.
    pub fn outliers(&self) -> u64 {
        self.tracks.values().map(|t| t.tracker.stats.outliers).sum()
    }
}
