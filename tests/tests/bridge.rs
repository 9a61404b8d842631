//! The Husky bridge end to end on loopback: a test peer speaking the ROS 2 conventions (rmw_zenoh
//! on Jazzy, zenoh-bridge-ros2dds on Humble) receives the commands as Twist CDR frames with their
//! attachments, sees the bridge in the ROS graph, sends odometry that reaches the mesh as robot
//! state; the watchdog stops the robot when the commands stop, on the e-stop, and when the
//! controller process is killed.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use push_husky_bridge::ros::{self, Bool, Odometry, Quaternion, Twist, TwistStamped, Vector3};
use push_husky_bridge::ros_zenoh::{Attachment, Convention, Naming};
use push_husky_bridge::typehash::Distro;
use push_node::zenoh::{self, Session};
use push_node::{now_ns, wait_for_service, Qos, Sequencer, TypedPublisher, TypedSubscriber};
use push_proto::keys::{self, Stream};
use push_proto::msg;
use push_tests::{client, endpoint, listen_flags, Service};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// A frame the ROS side received: when, (v, ω), and the attachment if any.
type Frames = Arc<Mutex<Vec<(Instant, f64, f64, Option<Attachment>)>>>;

async fn ros_cmd_listener(
    session: &Session,
    key: String,
    stamped: bool,
) -> (zenoh::pubsub::Subscriber<()>, Frames) {
    let frames: Frames = Arc::default();
    let sink = frames.clone();
    let sub = session
        .declare_subscriber(key)
        .callback(move |s| {
            let bytes = s.payload().to_bytes();
            let twist = if stamped {
                ros::from_cdr::<TwistStamped>(&bytes).map(|t| t.twist)
            } else {
                ros::from_cdr::<Twist>(&bytes)
            };
            let att = s
                .attachment()
                .map(|a| Attachment::decode(&a.to_bytes()).unwrap_or_else(|e| panic!("{e}")));
            let t = twist.unwrap_or_else(|e| panic!("not a twist: {e}"));
            if let Ok(mut f) = sink.lock() {
                f.push((Instant::now(), t.linear.x, t.angular.z, att));
            }
        })
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    (sub, frames)
}

fn snapshot(f: &Frames) -> Vec<(Instant, f64, f64, Option<Attachment>)> {
    f.lock().map(|v| v.clone()).unwrap_or_default()
}

async fn bridge(robot: &str, ep: &str, extra: &[&str]) -> (Service, Session) {
    let mut args: Vec<String> = ["bridge", "--namespace", "/a200_0000"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    args.extend(extra.iter().map(|s| s.to_string()));
    args.extend(listen_flags(robot, ep));
    let svc = Service::start(&args);
    let session = client(robot, ep).await;
    assert!(
        wait_for_service(&session, robot, "bridge", Duration::from_secs(20)).await,
        "bridge never became alive"
    );
    (svc, session)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rmw_zenoh_peer_gets_commands_sends_odometry_and_the_watchdog_stops_the_robot() {
    let robot = "bridgebot";
    let ep = endpoint();
    let (mut svc, session) = bridge(robot, &ep, &["--distro", "jazzy"]).await;
    let naming = Naming {
        convention: Convention::RmwZenoh,
        distro: Distro::Jazzy,
        domain: 0,
        namespace: "/a200_0000".into(),
        key_prefix: String::new(),
    };
    let cmd_key = naming
        .topic_key("cmd_vel", "geometry_msgs/msg/TwistStamped")
        .unwrap_or_else(|e| panic!("{e}"));
    let (_sub, frames) = ros_cmd_listener(&session, cmd_key, true).await;

    // The bridge is a node in the ROS graph, with a publisher on cmd_vel.
    let replies = session
        .liveliness()
        .get("@ros2_lv/0/**")
        .timeout(Duration::from_secs(2))
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let mut tokens = Vec::new();
    while let Ok(r) = replies.recv_async().await {
        if let Ok(s) = r.result() {
            tokens.push(s.key_expr().as_str().to_string());
        }
    }
    assert!(
        tokens
            .iter()
            .any(|t| t.ends_with("/NN/%/%a200_0000/push_husky_bridge")),
        "{tokens:?}"
    );
    assert!(
        tokens.iter().any(|t| t.contains("/MP/")
            && t.contains("%a200_0000%cmd_vel/geometry_msgs::msg::dds_::TwistStamped_/RIHS01_")),
        "{tokens:?}"
    );

    // Commands without the controller's liveliness token are not obeyed.
    let cmds: TypedPublisher<msg::VelocityCommand> =
        TypedPublisher::declare(&session, keys::stream(robot, Stream::CmdVel), Qos::Control)
            .await
            .unwrap_or_else(|e| panic!("{e}"));
    let mut seq = Sequencer::default();
    let cmd = |seq: &mut Sequencer, v: f64, w: f64| msg::VelocityCommand {
        header: Some(seq.header(now_ns(), "robot")),
        v,
        omega: w,
    };
    for _ in 0..3 {
        cmds.put(&cmd(&mut seq, 0.2, 0.0))
            .await
            .unwrap_or_else(|e| panic!("{e}"));
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert!(
        snapshot(&frames).iter().all(|f| f.1 == 0.0),
        "moved without a live controller"
    );

    // Now as the controller "mppi": 0.5 m/s and 1 rad/s asked, clamped to 0.3 / 0.3, ramped.
    let token = session
        .liveliness()
        .declare_token(keys::alive_token(robot, "mppi", &session.zid().to_string()))
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    tokio::time::sleep(Duration::from_millis(300)).await;
    let mut last_cmd = Instant::now();
    for _ in 0..15 {
        cmds.put(&cmd(&mut seq, 0.5, 1.0))
            .await
            .unwrap_or_else(|e| panic!("{e}"));
        last_cmd = Instant::now();
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let moving = snapshot(&frames);
    let nonzero: Vec<_> = moving.iter().filter(|f| f.1 > 0.0).collect();
    assert!(
        nonzero.len() >= 25,
        "about 20 Hz while commanding: {}",
        nonzero.len()
    );
    assert!(
        nonzero
            .iter()
            .all(|f| f.1 <= 0.3 + 1e-12 && f.2 <= 0.3 + 1e-12),
        "clamped"
    );
    assert!(
        nonzero.first().is_some_and(|f| f.1 < 0.1),
        "ramped from rest: {:?}",
        nonzero.first()
    );
    assert!(nonzero
        .last()
        .is_some_and(|f| (f.1 - 0.3).abs() < 1e-12 && (f.2 - 0.3).abs() < 1e-12));
    let seqs: Vec<i64> = moving
        .iter()
        .filter_map(|f| f.3.map(|a| a.sequence_number))
        .collect();
    assert_eq!(
        seqs.len(),
        moving.len(),
        "every rmw_zenoh sample has the attachment"
    );
    assert!(
        seqs.windows(2).all(|w| w[1] == w[0] + 1),
        "sequence numbers count up: {seqs:?}"
    );

    // The commands stop: zero within the 0.25 s timeout (a few ms of scheduling slack).
    tokio::time::sleep(Duration::from_millis(600)).await;
    let after = snapshot(&frames);
    let zero_at = after
        .iter()
        .find(|f| f.0 > last_cmd && f.1 == 0.0 && f.2 == 0.0)
        .map(|f| f.0.duration_since(last_cmd));
    let zero_at = zero_at.unwrap_or_else(|| panic!("no zero after the commands stopped"));
    assert!(
        zero_at >= Duration::from_millis(200) && zero_at <= Duration::from_millis(260),
        "zero {zero_at:?} after the last command"
    );
    let zeros = after
        .iter()
        .filter(|f| f.0 > last_cmd && f.1 == 0.0)
        .count();
    assert!(
        (5..=12).contains(&zeros),
        "a few zeros, then quiet: {zeros}"
    );

    // Odometry from the robot reaches the mesh as robot state; garbage first is dropped.
    let odom_states: TypedSubscriber<msg::RobotState> =
        TypedSubscriber::declare(&session, keys::stream(robot, Stream::Odom))
            .await
            .unwrap_or_else(|e| panic!("{e}"));
    let odom_key = naming
        .topic_key("platform/odom/filtered", "nav_msgs/msg/Odometry")
        .unwrap_or_else(|e| panic!("{e}"));
    session
        .put(odom_key.clone(), vec![1u8, 2, 3])
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let mut o = Odometry::default();
    o.header.stamp = ros::Time {
        sec: 100,
        nanosec: 5,
    };
    o.header.frame_id = "odom".into();
    o.child_frame_id = "base_link".into();
    o.pose.pose.position = Vector3 {
        x: 1.5,
        y: -0.5,
        z: 0.0,
    };
    o.pose.pose.orientation = Quaternion::from_yaw(0.4);
    o.twist.twist = Twist {
        linear: Vector3 {
            x: 0.25,
            y: 0.0,
            z: 0.0,
        },
        angular: Vector3 {
            x: 0.0,
            y: 0.0,
            z: 0.1,
        },
    };
    let att = Attachment {
        sequence_number: 1,
        source_timestamp: now_ns() as i64,
        gid: [7; 16],
    };
    session
        .put(odom_key, ros::to_cdr(&o).unwrap_or_else(|e| panic!("{e}")))
        .attachment(att.encode().to_vec())
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let r = odom_states
        .recv_timeout(Duration::from_secs(3))
        .await
        .unwrap_or_else(|| panic!("odometry never reached the mesh"))
        .msg;
    assert!(
        (r.x - 1.5).abs() < 1e-12
            && (r.y + 0.5).abs() < 1e-12
            && (r.theta - 0.4).abs() < 1e-9
            && (r.v - 0.25).abs() < 1e-12
            && (r.omega - 0.1).abs() < 1e-12,
        "{r:?}"
    );
    assert_eq!(r.header.as_ref().map(|h| h.stamp_ns), Some(100_000_000_005));

    // The e-stop: zero at once, and commands are refused while it is set.
    for _ in 0..5 {
        cmds.put(&cmd(&mut seq, 0.2, 0.0))
            .await
            .unwrap_or_else(|e| panic!("{e}"));
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let estop_key = naming
        .topic_key("platform/emergency_stop", "std_msgs/msg/Bool")
        .unwrap_or_else(|e| panic!("{e}"));
    let pressed = Instant::now();
    session
        .put(
            estop_key,
            ros::to_cdr(&Bool { data: true }).unwrap_or_else(|e| panic!("{e}")),
        )
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    for _ in 0..4 {
        cmds.put(&cmd(&mut seq, 0.2, 0.0))
            .await
            .unwrap_or_else(|e| panic!("{e}"));
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let f = snapshot(&frames);
    let stop = f
        .iter()
        .find(|x| x.0 > pressed && x.1 == 0.0)
        .map(|x| x.0.duration_since(pressed))
        .unwrap_or_else(|| panic!("no zero on e-stop"));
    assert!(
        stop < Duration::from_millis(100),
        "zero {stop:?} after the e-stop"
    );
    assert!(
        f.iter()
            .filter(|x| x.0 > pressed + stop)
            .all(|x| x.1 == 0.0),
        "moved during the e-stop"
    );
    drop(token);
    assert!(
        svc.terminate(Duration::from_secs(10))
            .is_some_and(|s| s.success()),
        "bridge did not stop cleanly"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ros2dds_peer_gets_plain_twists_and_a_killed_controller_stops_the_robot() {
    let robot = "ddsbot";
    let ep = endpoint();
    let (_svc, session) = bridge(
        robot,
        &ep,
        &[
            "--distro",
            "humble",
            "--convention",
            "ros2dds",
            "--controller",
            "teleop",
        ],
    )
    .await;
    let (_sub, frames) = ros_cmd_listener(&session, "a200_0000/cmd_vel".into(), false).await;
    let mut drive_args: Vec<String> = [
        "bridge", "drive", "--v", "0.2", "--omega", "-0.1", "--as", "teleop",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    drive_args.extend(
        push_node::MeshArgs::loopback(robot, "client", &[], std::slice::from_ref(&ep)).to_flags(),
    );
    let mut drive = Service::start(&drive_args);
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(15)
        && snapshot(&frames)
            .iter()
            .filter(|f| (f.1 - 0.2).abs() < 1e-12)
            .count()
            < 5
    {
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let before = snapshot(&frames);
    assert!(
        before
            .iter()
            .any(|f| (f.1 - 0.2).abs() < 1e-12 && (f.2 + 0.1).abs() < 1e-12),
        "the drive command reached the robot: {} frames",
        before.len()
    );
    assert!(
        before.iter().all(|f| f.3.is_none()),
        "no attachment in the DDS-bridge convention"
    );
    // An impostor: another session declares the controller's name and sends 0.25 m/s. Its
    // commands are dropped while the real controller drives, and after it is killed.
    let impostor = client(robot, &ep).await;
    let _fake_token = impostor
        .liveliness()
        .declare_token(keys::alive_token(
            robot,
            "teleop",
            &impostor.zid().to_string(),
        ))
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let fake_cmds: TypedPublisher<msg::VelocityCommand> =
        TypedPublisher::declare(&impostor, keys::stream(robot, Stream::CmdVel), Qos::Control)
            .await
            .unwrap_or_else(|e| panic!("{e}"));
    let faking = tokio::spawn(async move {
        let mut seq = Sequencer::default();
        for _ in 0..30 {
            let c = msg::VelocityCommand {
                header: Some(seq.header(now_ns(), "robot")),
                v: 0.25,
                omega: 0.0,
            };
            let _ = fake_cmds.put(&c).await;
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    });
    tokio::time::sleep(Duration::from_millis(400)).await;
    let killed = Instant::now();
    drive.kill9();
    tokio::time::sleep(Duration::from_millis(600)).await;
    let _ = faking.await;
    let after = snapshot(&frames);
    assert!(
        after.iter().all(|f| (f.1 - 0.25).abs() > 1e-9),
        "the impostor's commands reached the robot"
    );
    let zero = after
        .iter()
        .find(|f| f.0 > killed && f.1 == 0.0)
        .map(|f| f.0.duration_since(killed))
        .unwrap_or_else(|| panic!("no zero after kill -9"));
    assert!(
        zero <= Duration::from_millis(250),
        "zero {zero:?} after the controller was killed"
    );
    assert!(after
        .iter()
        .filter(|f| f.0 > killed + zero)
        .all(|f| f.1 == 0.0));
}
