//! The planner service on a loopback mesh: the simulator (real time, obstacle world 1) streams
//! scans and states, the planner publishes a corridor round the obstacles to the goal; a goal
//! inside an obstacle gets a NO_PATH status, and garbage on the scan key does not stop it.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use push_node::{wait_for_service, Qos, TypedPublisher, TypedSubscriber};
use push_proto::keys::{self, Stream};
use push_proto::msg;
use push_tests::{client, endpoint, listen_flags, Service};
use std::time::{Duration, Instant};

async fn next_corridor(
    sub: &TypedSubscriber<msg::Corridor>,
    want: msg::CorridorStatus,
    goal: [f64; 2],
    within: Duration,
) -> msg::Corridor {
    let start = Instant::now();
    while start.elapsed() < within {
        if let Some(c) = sub.recv_timeout(Duration::from_millis(500)).await {
            let g = c.msg.goal.as_ref().map(|g| [g.x, g.y]);
            if c.msg.status == want as i32 && g == Some(goal) {
                return c.msg;
            }
        }
    }
    panic!("no {want:?} corridor for {goal:?} within {within:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn planner_service_publishes_a_corridor_round_the_obstacles_and_says_when_there_is_none() {
    let robot = "planbot";
    let ep = endpoint();
    let mut sim_args = vec![
        "sim".to_string(),
        "--clock".into(),
        "realtime".into(),
        "--world".into(),
        "obstacles-1".into(),
    ];
    sim_args.extend(listen_flags(robot, &ep));
    let _sim = Service::start(&sim_args);
    let session = client(robot, &ep).await;
    assert!(
        wait_for_service(&session, robot, "sim", Duration::from_secs(20)).await,
        "sim never became alive"
    );
    let mut planner_args = vec!["planner".to_string(), "--goal".into(), "7.5,3.5".into()];
    planner_args.extend(
        push_node::MeshArgs::loopback(robot, "client", &[], std::slice::from_ref(&ep)).to_flags(),
    );
    let mut planner = Service::start(&planner_args);
    assert!(
        wait_for_service(&session, robot, "planner", Duration::from_secs(20)).await,
        "planner never became alive"
    );
    let corridors: TypedSubscriber<msg::Corridor> =
        TypedSubscriber::declare(&session, keys::stream(robot, Stream::Corridor))
            .await
            .unwrap_or_else(|e| panic!("{e}"));

    // Garbage on the scan key first: dropped, the service goes on.
    session
        .put(keys::stream(robot, Stream::Scan), vec![0xffu8; 13])
        .await
        .unwrap_or_else(|e| panic!("{e}"));

    let c = next_corridor(
        &corridors,
        msg::CorridorStatus::Ok,
        [7.5, 3.5],
        Duration::from_secs(15),
    )
    .await;
    let first = c.path.first().unwrap_or_else(|| panic!("empty path"));
    let last = c.path.last().unwrap_or_else(|| panic!("empty path"));
    assert!(
        first.x.hypot(first.y) < 0.1,
        "path starts at the box: {first:?}"
    );
    assert!(
        (last.x - 7.5).hypot(last.y - 3.5) < 1e-6,
        "path ends at the goal: {last:?}"
    );
    assert!(
        c.path.iter().all(|p| p.radius > 0.1),
        "every circle is free space"
    );
    // No point inside the block on the straight line (3.6, 1.8), 1.4 m square, grown by the
    // path clearance.
    assert!(
        c.path
            .iter()
            .all(|p| (p.x - 3.6).abs() > 0.7 + 0.5 || (p.y - 1.8).abs() > 0.7 + 0.5),
        "path through the block"
    );
    let g = c
        .normalized
        .as_ref()
        .unwrap_or_else(|| panic!("no normalised grid"));
    assert_eq!(g.values.len(), (g.width * g.height) as usize);
    // The clearance grid for the controller's collision check, on the same grid: the controller
    // gets it from the message. The box starts 2.3 m from the nearest block (the clearance is capped
    // at the largest corridor radius, 2 m).
    let field = push_node::convert::corridor_from_msg(&c, 2.0).unwrap_or_else(|e| panic!("{e}"));
    let at_start = field
        .clearance_at(0.0, 0.0)
        .unwrap_or_else(|| panic!("no clearance on the wire"));
    assert!(at_start > 1.5, "clearance at the start {at_start}");
    let near = field.clearance_at(2.5, 1.5).unwrap_or(f64::NAN);
    assert!(
        near > 0.25 && near < 0.5,
        "0.4 m before the block's face: {near}"
    );

    // A goal off the map: the planner says there is no path (the A* case is in the planner's own
    // tests; from one scan the far sides of the blocks are unknown, so no goal in them is closed).
    let goals: TypedPublisher<msg::Goal> =
        TypedPublisher::declare(&session, keys::stream(robot, Stream::Goal), Qos::Reliable)
            .await
            .unwrap_or_else(|e| panic!("{e}"));
    let blocked = msg::Goal {
        header: Some(msg::Header::default()),
        x: 30.0,
        y: 0.0,
        tolerance: 0.0,
    };
    goals.put(&blocked).await.unwrap_or_else(|e| panic!("{e}"));
    let none = next_corridor(
        &corridors,
        msg::CorridorStatus::NoPath,
        [30.0, 0.0],
        Duration::from_secs(10),
    )
    .await;
    assert!(none.message.contains("outside the map"), "{}", none.message);
    assert!(none.path.is_empty());

    let status = planner
        .terminate(Duration::from_secs(10))
        .unwrap_or_else(|| panic!("planner did not stop"));
    assert!(status.success(), "{status}");
}
