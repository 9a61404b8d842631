//! The mocap service end to end: a NatNet test server on loopback (in this process) streams a
//! robot and a box at 120 Hz; the service (its own process) parses, filters and publishes, and a
//! subscriber here receives robot and box state with the velocities the bodies move at. Its
//! capture replays through the filter offline; poses from the generic source work the same.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use push_harness::natnet_server::TestServer;
use push_mocap::natnet::{
    Description, FrameOfData, ModelDef, RigidBody, RigidBodyDescription, Version,
};
use push_node::{wait_for_service, Qos, TypedPublisher, TypedSubscriber};
use push_proto::keys::{self, Stream};
use push_proto::msg;
use push_tests::{client, endpoint, listen_flags, Service};
use std::net::{Ipv4Addr, SocketAddr};
use std::time::Duration;

const RATE: f64 = 120.0;
const SPEED: f64 = 0.3;

fn model() -> ModelDef {
    let rb = |name: &str, id| {
        Description::RigidBody(RigidBodyDescription {
            name: name.into(),
            id,
            parent_id: -1,
            ..RigidBodyDescription::default()
        })
    };
    ModelDef {
        descriptions: vec![rb("husky", 1), rb("box", 2), rb("wand", 3)],
    }
}

/// Frame `i`: robot driving along world +x at SPEED, heading 0, the box 0.66 m ahead; y-up mocap
/// coordinates (world (x, y) = mocap (x, −z)). The wand is never tracked.
fn frame(i: u64) -> FrameOfData {
    let t = i as f64 / RATE;
    let x = (1.0 + SPEED * t) as f32;
    let body = |id, x: f32, valid: bool| RigidBody {
        id,
        position: [x, 0.3, 0.5],
        orientation: [0.0, 0.0, 0.0, 1.0],
        mean_error: 0.0002,
        params: valid as i16,
    };
    FrameOfData {
        frame_number: i as i32,
        rigid_bodies: vec![
            body(1, x, true),
            body(2, x + 0.66, true),
            body(3, 0.0, false),
        ],
        timestamp: 10.0 + t,
        ..FrameOfData::default()
    }
}

fn free_udp_port() -> u16 {
    push_harness::eval_twin::free_udp_port().unwrap_or_else(|e| panic!("{e}"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn natnet_frames_become_robot_and_box_state_on_the_mesh() {
    let robot = "mocapbot";
    let ep = endpoint();
    let data_port = free_udp_port();
    let server = TestServer::start(
        SocketAddr::from((Ipv4Addr::LOCALHOST, 0)),
        Version::V4_1,
        model(),
        data_port,
    )
    .await
    .unwrap_or_else(|e| panic!("{e}"));
    let command_port = server
        .command_addr()
        .unwrap_or_else(|e| panic!("{e}"))
        .port();
    let dir = std::env::temp_dir().join(format!("push-mocap-e2e-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
    let capture = dir.join("capture.mcap");
    let mut args: Vec<String> = [
        "mocap",
        "--unicast",
        "--server",
        "127.0.0.1",
        "--command-port",
        &command_port.to_string(),
        "--data-port",
        &data_port.to_string(),
        "--capture",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    args.push(capture.display().to_string());
    args.extend(listen_flags(robot, &ep));
    let mut svc = Service::start(&args);
    let session = client(robot, &ep).await;
    assert!(
        wait_for_service(&session, robot, "mocap", Duration::from_secs(20)).await,
        "mocap never became alive"
    );
    let states: TypedSubscriber<msg::PushState> =
        TypedSubscriber::declare(&session, keys::stream(robot, Stream::State))
            .await
            .unwrap_or_else(|e| panic!("{e}"));
    let full: TypedSubscriber<msg::PushState> =
        TypedSubscriber::declare(&session, keys::stream(robot, Stream::MocapState))
            .await
            .unwrap_or_else(|e| panic!("{e}"));
    let bodies: TypedSubscriber<msg::MocapFrame> =
        TypedSubscriber::declare(&session, keys::stream(robot, Stream::MocapBodies))
            .await
            .unwrap_or_else(|e| panic!("{e}"));
    for _ in 0..200 {
        if server.clients() > 0 {
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert!(
        server.clients() > 0,
        "the service never connected to the NatNet server"
    );
    tokio::time::sleep(Duration::from_millis(500)).await;

    // A malformed datagram on the data port first: counted and dropped.
    let junk = std::net::UdpSocket::bind("127.0.0.1:0").unwrap_or_else(|e| panic!("{e}"));
    junk.send_to(&[7, 0, 200, 0, 1, 2, 3], ("127.0.0.1", data_port))
        .unwrap_or_else(|e| panic!("{e}"));

    let frames = 240u64;
    let mut ticker = tokio::time::interval(Duration::from_secs_f64(1.0 / RATE));
    for i in 0..frames {
        ticker.tick().await;
        assert_eq!(server.send_frame(&frame(i)).await, 1);
    }
    tokio::time::sleep(Duration::from_millis(500)).await;

    let mut decimated = Vec::new();
    while let Some(s) = states.try_recv() {
        decimated.push(s.msg);
    }
    let mut full_rate = 0;
    while full.try_recv().is_some() {
        full_rate += 1;
    }
    let mut last_frame = None;
    let mut body_frames = 0;
    while let Some(f) = bodies.try_recv() {
        body_frames += 1;
        last_frame = Some(f.msg);
    }
    // State streams drop on congestion by design (the latest value wins), so a loaded test machine
    // may lose a few; `pushctl bench mocap` measures the loss on an idle one (none).
    assert!(
        body_frames >= frames * 95 / 100,
        "{body_frames} of {frames} frames published"
    );
    assert!(
        full_rate >= frames * 95 / 100,
        "{full_rate} full-rate states"
    );
    assert!(
        (18..=22).contains(&decimated.len()),
        "{} states at 10 Hz over 2 s",
        decimated.len()
    );
    let last = decimated.last().unwrap_or_else(|| panic!("no state"));
    let r = last.robot.as_ref().unwrap_or_else(|| panic!("no robot"));
    let o = last.object.as_ref().unwrap_or_else(|| panic!("no object"));
    assert!((r.v - SPEED).abs() < 0.02, "robot speed {}", r.v);
    assert!(
        r.omega.abs() < 0.05 && r.theta.abs() < 0.01,
        "robot heading {} rate {}",
        r.theta,
        r.omega
    );
    assert!(
        (r.y + 0.5).abs() < 1e-3,
        "mocap z = 0.5 is world y = -0.5: {}",
        r.y
    );
    assert!(
        (o.vx - SPEED).abs() < 0.02 && o.vy.abs() < 0.02,
        "box velocity ({}, {})",
        o.vx,
        o.vy
    );
    assert!((o.x - r.x - 0.66).abs() < 2e-3);
    assert_eq!((r.covariance.len(), o.covariance.len()), (25, 36));
    assert!(
        last.contact.as_ref().is_some_and(|c| c.in_contact),
        "box on the bumper"
    );
    let f = last_frame.unwrap_or_else(|| panic!("no body frame"));
    assert!(f.parse_errors >= 1, "the junk datagram was counted");
    let names: Vec<&str> = f.bodies.iter().map(|b| b.name.as_str()).collect();
    assert!(
        names.contains(&"husky") && names.contains(&"box"),
        "{names:?}"
    );
    assert!(
        f.bodies.iter().all(|b| b.name != "wand"),
        "a body never tracked has no state"
    );

    assert!(
        svc.terminate(Duration::from_secs(10))
            .is_some_and(|s| s.success()),
        "mocap did not stop cleanly"
    );

    // The capture replays through the filter offline, with the same result.
    let csv = dir.join("replayed.csv");
    let mut replay_args: Vec<String> = ["mocap", "--speed", "0", "--replay"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    replay_args.push(capture.display().to_string());
    replay_args.push("--out".into());
    replay_args.push(csv.display().to_string());
    replay_args.extend(listen_flags(robot, &endpoint()));
    let mut replay = Service::start(&replay_args);
    let mut status = None;
    for _ in 0..200 {
        if let Ok(Some(s)) = replay.child.try_wait() {
            status = Some(s);
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert!(
        status.is_some_and(|s| s.success()),
        "replay failed or hung: {status:?}"
    );
    let text = std::fs::read_to_string(&csv).unwrap_or_else(|e| panic!("{e}"));
    let husky: Vec<Vec<f64>> = text
        .lines()
        .skip(1)
        .filter(|l| l.split(',').nth(1) == Some("husky"))
        .map(|l| l.split(',').filter_map(|v| v.parse().ok()).collect())
        .collect();
    assert!(
        husky.len() >= frames as usize - 2,
        "{} replayed husky rows",
        husky.len()
    );
    let end = husky.last().unwrap_or_else(|| panic!("no rows"));
    assert!((end[4] - SPEED).abs() < 0.02, "replayed vx {}", end[4]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn poses_from_the_generic_source_become_state() {
    let robot = "posebot";
    let ep = endpoint();
    let mut args: Vec<String> = ["mocap", "--poses-only", "--config"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let dir = std::env::temp_dir().join(format!("push-mocap-poses-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
    // Poses already z-up (as from ROS).
    std::fs::write(
        dir.join("mocap.toml"),
        "[frames]\nup_axis = \"z\"\n[publish]\nstate_rate = 0.0\n",
    )
    .unwrap_or_else(|e| panic!("{e}"));
    args.push(dir.join("mocap.toml").display().to_string());
    args.extend(listen_flags(robot, &ep));
    let _svc = Service::start(&args);
    let session = client(robot, &ep).await;
    assert!(
        wait_for_service(&session, robot, "mocap", Duration::from_secs(20)).await,
        "mocap never became alive"
    );
    let states: TypedSubscriber<msg::PushState> =
        TypedSubscriber::declare(&session, keys::stream(robot, Stream::State))
            .await
            .unwrap_or_else(|e| panic!("{e}"));
    let poses: TypedPublisher<msg::BodyPose> =
        TypedPublisher::declare(&session, keys::stream(robot, Stream::MocapPose), Qos::State)
            .await
            .unwrap_or_else(|e| panic!("{e}"));
    tokio::time::sleep(Duration::from_millis(500)).await;
    // Robot turning in place at 0.2 rad/s, the box still: 100 Hz for 1.5 s.
    let t0 = 1_000_000_000_000u64;
    let mut ticker = tokio::time::interval(Duration::from_millis(10));
    for i in 0..150u64 {
        ticker.tick().await;
        let stamp = t0 + i * 10_000_000;
        let yaw = 0.2 * i as f64 * 0.01;
        let header = Some(msg::Header {
            stamp_ns: stamp,
            seq: i,
            frame_id: "mocap".into(),
        });
        let robot_pose = msg::BodyPose {
            header: header.clone(),
            name: "husky".into(),
            x: 1.0,
            y: 2.0,
            z: 0.0,
            qx: 0.0,
            qy: 0.0,
            qz: (yaw / 2.0).sin(),
            qw: (yaw / 2.0).cos(),
            tracking_valid: true,
        };
        let box_pose = msg::BodyPose {
            header,
            name: "box".into(),
            x: 1.7,
            y: 2.0,
            z: 0.1,
            qx: 0.0,
            qy: 0.0,
            qz: 0.0,
            qw: 1.0,
            tracking_valid: true,
        };
        poses
            .put(&robot_pose)
            .await
            .unwrap_or_else(|e| panic!("{e}"));
        poses.put(&box_pose).await.unwrap_or_else(|e| panic!("{e}"));
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let mut last = None;
    while let Some(s) = states.try_recv() {
        last = Some(s.msg);
    }
    let last = last.unwrap_or_else(|| panic!("no state from the generic source"));
    let r = last.robot.unwrap_or_else(|| panic!("no robot"));
    assert!(
        (r.omega - 0.2).abs() < 0.02 && r.v.abs() < 0.01,
        "robot ω {} v {}",
        r.omega,
        r.v
    );
    assert!((r.x - 1.0).abs() < 1e-3 && (r.y - 2.0).abs() < 1e-3);
    let _ = std::fs::remove_dir_all(&dir);
}
