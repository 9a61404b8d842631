//! The planner as a Zenoh service: LiDAR scans (`push/<robot>/scan`) and the robot and box state
//! (`push/<robot>/state`) in, the pushing corridor (`push/<robot>/corridor`) out for the goal on
//! `push/<robot>/goal` (or the configured one). Every scan updates the map incrementally; the
//! corridor is planned again when [`replan_reason`] says so, and the latest is republished every
//! second for controllers that join late. No path is a `CORRIDOR_STATUS_NO_PATH` message with the
//! reason, never a crash; a malformed scan is counted and dropped.

use crate::occupancy::ScanRays;
use crate::planner::{replan_reason, Planner, PlannerConfig};
use push_models::corridor::CorridorField;
use push_models::geometry::OrientedRect;
use push_models::Pose2;
use push_node::{
    now_ns, CallbackSubscriber, Node, NodeError, Qos, Received, Sequencer, TypedPublisher,
    TypedSubscriber,
};
use push_proto::keys::Stream;
use push_proto::msg;
use std::future::Future;
use std::sync::{Arc, Mutex};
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
    }
}

/// Runs the planner until `shutdown` resolves.
pub async fn run(
    node: &Node,
    cfg: ServiceConfig,
    shutdown: impl Future<Output = ()>,
) -> Result<ServiceStats, NodeError> {
    let state: Arc<Mutex<Option<msg::PushState>>> = Arc::new(Mutex::new(None));
    let sink = state.clone();
    let _states = CallbackSubscriber::declare(
        node.session(),
        node.key(Stream::State),
        move |r: Received<msg::PushState>| {
            if let Ok(mut s) = sink.lock() {
                *s = Some(r.msg);
            }
        },
    )
    .await?;
    let goal_slot: Arc<Mutex<Option<[f64; 2]>>> = Arc::new(Mutex::new(cfg.goal));
    let goal_sink = goal_slot.clone();
    let _goals = CallbackSubscriber::declare(
        node.session(),
        node.key(Stream::Goal),
        move |g: Received<msg::Goal>| {
            if g.msg.x.is_finite() && g.msg.y.is_finite() {
                if let Ok(mut s) = goal_sink.lock() {
                    *s = Some([g.msg.x, g.msg.y]);
                }
            }
        },
    )
    .await?;
    let scans: TypedSubscriber<msg::LaserScan> =
        TypedSubscriber::declare(node.session(), node.key(Stream::Scan)).await?;
    let out: TypedPublisher<msg::Corridor> =
        TypedPublisher::declare(node.session(), node.key(Stream::Corridor), Qos::Reliable).await?;
    let mut planner = Planner::new(cfg.planner);
    let mut corridor: Option<CorridorField> = None;
    let mut last_msg: Option<msg::Corridor> = None;
    let mut planned_for: Option<[f64; 2]> = None;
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
            tracing::warn!("malformed scan dropped (no sensor pose or non-finite angles)");
            continue;
        };
        let current = state.lock().ok().and_then(|s| s.clone());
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
        let update = planner.integrate_scan(&rays, Some(&footprint));
        stats.scans += 1;
        let Some(goal) = goal_slot.lock().ok().and_then(|g| *g) else {
            continue;
        };
        let (r, o) = ([robot.pose.x, robot.pose.y], [object.pose.x, object.pose.y]);
        let reason = if planned_for != Some(goal) {
            Some("new goal")
        } else {
            replan_reason(corridor.as_ref(), &update.changes, r, o)
        };
        let Some(reason) = reason else { continue };
        stats.plans += 1;
        planned_for = Some(goal);
        let header = seq.header(now_ns(), "world");
        let m = match planner.plan(o, goal) {
            Ok(f) => {
                let m = push_node::convert::corridor_to_msg(&f, header, goal);
                tracing::debug!(reason, points = f.points.len(), "corridor planned");
                corridor = Some(f);
                m
            }
            Err(e) => {
                stats.no_path += 1;
                tracing::warn!(error = %e, reason, "no corridor");
                corridor = None;
                status_msg(header, msg::CorridorStatus::NoPath, e.to_string(), goal)
            }
        };
        out.put(&m).await?;
        last_msg = Some(m);
        last_sent = Instant::now();
        stats.max_ms = stats.max_ms.max(start.elapsed().as_secs_f64() * 1e3);
    }
}
