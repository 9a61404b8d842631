//! Two processes on loopback: the simulator service publishes state, a client sends commands,
//! the box moves; liveliness shows the simulator and goes away when it is killed.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use push_node::convert::push_state_from_msg;
use push_node::{
    list_alive, now_ns, query, wait_for_service, Qos, Sequencer, TypedPublisher, TypedSubscriber,
};
use push_proto::keys::{self, Stream};
use push_proto::msg;
use push_tests::{client, endpoint, listen_flags, Service};
use std::time::Duration;

async fn alive_services(session: &push_node::zenoh::Session) -> Vec<String> {
    list_alive(session, Duration::from_millis(500))
        .await
        .unwrap_or_default()
        .into_iter()
        .map(|a| a.service)
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn simulator_moves_the_box_on_commands_over_the_mesh() {
    let robot = "meshbot";
    let ep = endpoint();
    let mut args = vec![
        "sim".to_string(),
        "--clock".into(),
        "lockstep".into(),
        "--seed".into(),
        "3".into(),
    ];
    args.extend(listen_flags(robot, &ep));
    let mut sim = Service::start(&args);
    let session = client(robot, &ep).await;
    assert!(
        wait_for_service(&session, robot, "sim", Duration::from_secs(20)).await,
        "sim never became alive"
    );

    let states: TypedSubscriber<msg::PushState> =
        TypedSubscriber::declare(&session, keys::stream(robot, Stream::State))
            .await
            .unwrap_or_else(|e| panic!("{e}"));
    let commands: TypedPublisher<msg::VelocityCommand> =
        TypedPublisher::declare(&session, keys::stream(robot, Stream::CmdVel), Qos::Control)
            .await
            .unwrap_or_else(|e| panic!("{e}"));

    // Start from a known episode: the reset queryable answers with the initial state.
    let reset = msg::ResetRequest {
        header: Some(msg::Header::default()),
        seed: 3,
        ..Default::default()
    };
    let reply: msg::ResetReply = query(
        &session,
        &keys::stream(robot, Stream::SimReset),
        &reset,
        Duration::from_secs(5),
    )
    .await
    .unwrap_or_else(|e| panic!("reset: {e}"));
    let (_, object0) = reply
        .state
        .as_ref()
        .and_then(push_state_from_msg)
        .unwrap_or_else(|| panic!("reset reply without state"));
    while states.try_recv().is_some() {}

    // Impossible starts are refused with the reason, and the episode goes on.
    let pose = |x: f64, y: f64| msg::Pose2D { x, y, theta: 0.0 };
    for (robot_pose, object_pose, why) in [
        (pose(-0.655, 0.0), pose(-0.3, 0.0), "inside the box"),
        (pose(1e300, 0.0), pose(0.0, 0.0), "robot.x"),
    ] {
        let bad = msg::ResetRequest {
            header: Some(msg::Header::default()),
            seed: 4,
            has_start: true,
            robot: Some(robot_pose),
            object: Some(object_pose),
        };
        let r: msg::ResetReply = query(
            &session,
            &keys::stream(robot, Stream::SimReset),
            &bad,
            Duration::from_secs(5),
        )
        .await
        .unwrap_or_else(|e| panic!("reset: {e}"));
        assert!(r.error.contains(why), "{why}: {:?}", r.error);
        assert_eq!(r.episode, reply.episode, "the episode goes on");
    }

    // Garbage and invalid commands first: logged and dropped by the service, which keeps serving.
    session
        .put(keys::stream(robot, Stream::CmdVel), vec![0xffu8; 9])
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let nan = msg::VelocityCommand {
        header: Some(msg::Header::default()),
        v: f64::NAN,
        omega: 0.0,
    };
    commands.put(&nan).await.unwrap_or_else(|e| panic!("{e}"));

    let mut seq = Sequencer::default();
    let mut last = None;
    for _ in 0..30 {
        let c = msg::VelocityCommand {
            header: Some(seq.header(now_ns(), "robot")),
            v: 0.3,
            omega: 0.0,
        };
        commands.put(&c).await.unwrap_or_else(|e| panic!("{e}"));
        // Lockstep: one state per command.
        let s = states
            .recv_timeout(Duration::from_secs(5))
            .await
            .unwrap_or_else(|| panic!("no state after a command"));
        last = Some(s.msg);
    }
    let last = last.unwrap_or_else(|| panic!("no states"));
    let (_, object) = push_state_from_msg(&last).unwrap_or_else(|| panic!("state without object"));
    assert!(
        object.pose.x - object0.pose.x > 0.5,
        "box moved only {} m",
        object.pose.x - object0.pose.x
    );
    assert!(
        last.contact.as_ref().is_some_and(|c| c.in_contact),
        "still pushing"
    );
    assert_eq!(
        last.header.as_ref().map(|h| h.stamp_ns),
        Some(3_000_000_000),
        "lockstep stamps are simulated time"
    );

    assert!(alive_services(&session).await.contains(&"sim".to_string()));
    sim.kill9();
    let mut gone = false;
    for _ in 0..50 {
        if !alive_services(&session).await.contains(&"sim".to_string()) {
            gone = true;
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert!(gone, "liveliness token still there after kill -9");
    let _ = session.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn real_time_simulator_streams_state_and_stops_on_sigterm() {
    let robot = "rtbot";
    let ep = endpoint();
    let mut args = vec!["sim".to_string(), "--clock".into(), "realtime".into()];
    args.extend(listen_flags(robot, &ep));
    let mut sim = Service::start(&args);
    let session = client(robot, &ep).await;
    assert!(wait_for_service(&session, robot, "sim", Duration::from_secs(20)).await);
    let states: TypedSubscriber<msg::PushState> =
        TypedSubscriber::declare(&session, keys::stream(robot, Stream::State))
            .await
            .unwrap_or_else(|e| panic!("{e}"));
    let scans: TypedSubscriber<msg::LaserScan> =
        TypedSubscriber::declare(&session, keys::stream(robot, Stream::Scan))
            .await
            .unwrap_or_else(|e| panic!("{e}"));
    let mut n = 0;
    let mut last_stamp = 0;
    let start = std::time::Instant::now();
    while start.elapsed() < Duration::from_secs(1) {
        if let Some(s) = states.recv_timeout(Duration::from_millis(500)).await {
            let stamp = s.msg.header.as_ref().map_or(0, |h| h.stamp_ns);
            assert!(stamp > last_stamp, "stamps increase");
            last_stamp = stamp;
            n += 1;
        }
    }
    // 120 Hz nominal; a loaded CI machine still delivers well over half.
    assert!(n > 60, "only {n} states in 1 s");
    let scan = scans
        .recv_timeout(Duration::from_secs(2))
        .await
        .unwrap_or_else(|| panic!("no scan"));
    assert_eq!(scan.msg.ranges.len(), 360);
    let status = sim
        .terminate(Duration::from_secs(5))
        .unwrap_or_else(|| panic!("sim did not exit on SIGTERM"));
    assert!(status.success(), "graceful exit: {status}");
    let _ = session.close().await;
}
