//! The planner as a Zenoh service: LiDAR scans (`push/<robot>/scan`) and the robot and box state
//! (`push/<robot>/state`) in, the pushing corridor (`push/<robot>/corridor`) out for the goal on
//! `push/<robot>/goal` (or the configured one). Every scan updates the map incrementally; the
//! corridor is planned again when [`crate::replan_reason`] says so ([`Replanner`], the core), and the latest is republished every
//! second for controllers that join late. No path is a `CORRIDOR_STATUS_NO_PATH` message with the
//! reason, never a crash; a malformed scan is counted and dropped.

use crate::occupancy::ScanRays;
use crate::planner::PlannerConfig;
use crate::replan::{OnNoPath, Replan, Replanner};
use push_models::geometry::OrientedRect;
use push_models::Pose2;
use push_node::{
    now_ns, Latest, Node, NodeError, Qos, Received, Sequencer, TypedPublisher, TypedSubscriber,
};
use push_proto::keys::Stream;
use push_proto::msg;
use std::future::Future;
use std::time::{Duration, Instant};

/// Settings of the service.
#[derive(Debug, Clone)]
pub struct ServiceConfig {
    /// The pipeline.
    pub planner: PlannerConfig,
    /// Goal until one arrives on the mesh.
    pub goal: Option<[f64; 2]>,
    /// Box extents (x, y), m: its returns are not obstacles.
    pub object_size: [f64; 2],
    /// Republish period of the latest corridor.
    pub republish: Duration,
}

/// Counters the service keeps.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ServiceStats {
    /// Scans integrated.
    pub scans: u64,
    /// Scans dropped as malformed (no sensor pose, non-finite angles).
    pub malformed: u64,
    /// Corridors planned.
    pub plans: u64,
    /// Plans that found no path.
    pub no_path: u64,
    /// Slowest scan-to-corridor processing, ms.
    pub max_ms: f64,
}

/// The scan as the map reads it; `None` for a malformed message.
pub fn scan_rays(m: &msg::LaserScan) -> Option<ScanRays<'_>> {
    let p = m.sensor_pose.as_ref()?;
    let ok = [p.x, p.y, p.theta].iter().all(|v| v.is_finite())
        && m.angle_min.is_finite()
        && m.angle_increment.is_finite()
        && m.range_max.is_finite()
        && m.range_max > 0.0;
    ok.then(|| ScanRays {
        origin: [p.x, p.y],
        heading: p.theta,
        angle_min: m.angle_min as f64,
        angle_increment: m.angle_increment as f64,
        range_min: m.range_min as f64,
        range_max: m.range_max as f64,
        ranges: &m.ranges,
    })
}

fn status_msg(
    header: msg::Header,
    status: msg::CorridorStatus,
    message: String,
    goal: [f64; 2],
) -> msg::Corridor {
    let goal = Some(msg::Goal {
        header: Some(header.clone()),
        x: goal[0],
        y: goal[1],
        tolerance: 0.0,
    });
    msg::Corridor {
        header: Some(header),
        status: status as i32,
        message,
        path: Vec::new(),
        normalized: None,
        clearance: None,
        goal,
        nearest: Vec::new(),
    }
}

/// Runs the planner until `shutdown` resolves.
pub async fn run(
    node: &Node,
    cfg: ServiceConfig,
    shutdown: impl Future<Output = ()>,
) -> Result<ServiceStats, NodeError> {
    let state = Latest::subscribe(
        node.session(),
        node.key(Stream::State),
        None,
        |r: Received<msg::PushState>| Some(r.msg),
    )
    .await?;
    let goals = Latest::subscribe(
        node.session(),
        node.key(Stream::Goal),
        cfg.goal,
        |g: Received<msg::Goal>| {
            (g.msg.x.is_finite() && g.msg.y.is_finite()).then_some([g.msg.x, g.msg.y])
        },
    )
    .await?;
    let scans: TypedSubscriber<msg::LaserScan> =
        TypedSubscriber::declare(node.session(), node.key(Stream::Scan)).await?;
    let out: TypedPublisher<msg::Corridor> =
        TypedPublisher::declare(node.session(), node.key(Stream::Corridor), Qos::Reliable).await?;
    let mut replanner = Replanner::new(cfg.planner, OnNoPath::Drop);
    let mut last_msg: Option<msg::Corridor> = None;
    let mut stats = ServiceStats::default();
    let mut seq = Sequencer::default();
    let mut last_sent = Instant::now();
    tokio::pin!(shutdown);
    loop {
        let scan = tokio::select! {
            _ = &mut shutdown => return Ok(stats),
            s = scans.recv_timeout(cfg.republish) => s,
        };
        if last_sent.elapsed() >= cfg.republish {
            if let Some(m) = &last_msg {
                out.put(m).await?;
                last_sent = Instant::now();
            }
        }
        let Some(scan) = scan else { continue };
        let start = Instant::now();
        let Some(rays) = scan_rays(&scan.msg) else {
            stats.malformed += 1;
            push_node::warn_every_second!(
                "malformed scan dropped (no sensor pose or non-finite angles)"
            );
            continue;
        };
        let current = state.get();
        let Some((robot, object)) = current
            .as_ref()
            .and_then(push_node::convert::push_state_from_msg)
        else {
            continue; // without the box's pose its returns cannot be told from obstacles
        };
        let footprint = OrientedRect::new(
            Pose2::new(object.pose.x, object.pose.y, object.pose.theta),
            cfg.object_size[0] / 2.0,
            cfg.object_size[1] / 2.0,
        );
        let goal = goals.get();
        let outcome = replanner.on_scan(&rays, &footprint, [robot.pose.x, robot.pose.y], goal);
        stats.scans += 1;
        stats.plans = replanner.plans as u64;
        stats.no_path = replanner.no_path as u64;
        let m = match (outcome, goal) {
            (Replan::Planned { reason, field }, Some(goal)) => {
                tracing::debug!(reason, points = field.points.len(), "corridor planned");
                push_node::convert::corridor_to_msg(&field, seq.header(now_ns(), "world"), goal)
            }
            (Replan::NoPath { reason, error }, Some(goal)) => {
                push_node::warn_every_second!(%error, reason, "no corridor");
                let header = seq.header(now_ns(), "world");
                status_msg(header, msg::CorridorStatus::NoPath, error.to_string(), goal)
            }
            _ => continue,
        };
        out.put(&m).await?;
        last_msg = Some(m);
        last_sent = Instant::now();
        stats.max_ms = stats.max_ms.max(start.elapsed().as_secs_f64() * 1e3);
    }
}
