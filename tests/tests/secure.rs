//! The secure mesh against an intruder, on loopback with certificates made by `pushctl mesh
//! certs`: the router (the logger, as in the lab set-up) enforces the generated policy over
//! mutual TLS; the simulator runs as `sim`. Every check looks at the receiver's side, since a
//! denied put is silent to its sender, and each denial has its positive control: the identity
//! the policy grants it does the same thing, and it works.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use push_node::secure::SecureMode;
use push_node::zenoh::Session;
use push_node::{MeshArgs, TypedPublisher, TypedSubscriber};
use push_proto::keys::{self, Stream};
use push_proto::msg;
use push_tests::Service;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

const ROBOT: &str = "securebot";

fn certs(dir: &Path) {
    let out = std::process::Command::new(push_tests::pushctl())
        .args(["mesh", "certs", "--out"])
        .arg(dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn tls_endpoint() -> String {
    push_tests::endpoint().replace("tcp/", "tls/")
}

fn secure_flags(dir: &Path, ep: &str, mode: &str, identity: Option<&str>) -> Vec<String> {
    let (listen, connect) = if mode == "router" {
        (vec![ep.to_string()], vec![])
    } else {
        (vec![], vec![ep.to_string()])
    };
    let mut m =
        MeshArgs::loopback(ROBOT, mode, &listen, &connect).secured(Some(dir), SecureMode::Tls);
    m.identity = identity.map(str::to_string);
    m.to_flags()
}

fn mesh_as(dir: Option<&Path>, ep: &str, identity: &str) -> MeshArgs {
    let mut m =
        MeshArgs::loopback(ROBOT, "client", &[], &[ep.to_string()]).secured(dir, SecureMode::Tls);
    m.identity = Some(identity.to_string());
    m
}

async fn join(dir: &Path, ep: &str, identity: &str) -> Session {
    mesh_as(Some(dir), ep, identity)
        .open_with_retry(Duration::from_secs(20))
        .await
        .unwrap_or_else(|e| panic!("{identity} cannot join: {e}"))
}

/// The lab's router on the secure mesh of `dir`: the logger, recording to `base/lab.mcap`, as in
/// the lab set-up. Its endpoint and process.
fn secure_router(base: &Path, dir: &Path) -> (String, Service) {
    let ep = tls_endpoint();
    let mut args = vec![
        "log".to_string(),
        "record".into(),
        "--out".into(),
        base.join("lab.mcap").display().to_string(),
    ];
    args.extend(secure_flags(dir, &ep, "router", None));
    (ep, Service::start_logged(&args, &base.join("router.log")))
}

/// The router's log lines that contain every one of `words`.
fn router_lines(base: &Path, words: &[&str]) -> Vec<String> {
    std::fs::read_to_string(base.join("router.log"))
        .unwrap_or_default()
        .lines()
        .filter(|l| words.iter().all(|w| l.contains(w)))
        .map(str::to_string)
        .collect()
}

/// Robot poses while `f` runs for `secs`: (first x, last x, largest |v|).
async fn robot_motion(states: &TypedSubscriber<msg::PushState>, secs: f64) -> (f64, f64, f64) {
    while states.try_recv().is_some() {}
    let (mut first, mut last, mut vmax) = (f64::NAN, f64::NAN, 0.0f64);
    let start = Instant::now();
    while start.elapsed().as_secs_f64() < secs {
        if let Some(s) = states.recv_timeout(Duration::from_millis(200)).await {
            if let Some(r) = s.msg.robot {
                if first.is_nan() {
                    first = r.x;
                }
                last = r.x;
                vmax = vmax.max(r.v.abs());
            }
        }
    }
    (first, last, vmax)
}

async fn drive(session: &Session, v: f64, secs: f64) {
    let p: TypedPublisher<msg::VelocityCommand> = TypedPublisher::declare(
        session,
        keys::stream(ROBOT, Stream::CmdVel),
        push_node::Qos::Control,
    )
    .await
    .unwrap();
    let start = Instant::now();
    let mut seq = push_node::Sequencer::default();
    while start.elapsed().as_secs_f64() < secs {
        p.put(&msg::VelocityCommand {
            header: Some(seq.header(push_node::now_ns(), "robot")),
            v,
            omega: 0.0,
        })
        .await
        .unwrap();
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

async fn alive(session: &Session, service: &str) -> bool {
    push_node::list_alive(session, Duration::from_millis(800))
        .await
        .map(|l| l.iter().any(|s| s.robot == ROBOT && s.service == service))
        .unwrap_or(false)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_intruder_cannot_join_drive_reset_serve_or_set_the_goal() {
    let base = std::env::temp_dir().join(format!("push-secure-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    let (dir, foreign): (PathBuf, PathBuf) = (base.join("lab"), base.join("other-lab"));
    certs(&dir);
    certs(&foreign);
    let (ep, _router) = secure_router(&base, &dir);
    let mut sim_args = vec!["sim".to_string(), "--clock".into(), "realtime".into()];
    sim_args.extend(secure_flags(&dir, &ep, "client", None));
    let _sim = Service::start(&sim_args);
    let operator = join(&dir, &ep, "operator").await;
    assert!(
        push_node::wait_for_service(&operator, ROBOT, "sim", Duration::from_secs(20)).await,
        "the simulator joined the secure mesh"
    );

    // No certificate, or one from another CA: no session at all.
    let no_cert = mesh_as(None, &ep, "operator").open().await;
    assert!(no_cert.is_err(), "joined without a certificate");
    let plain = MeshArgs::loopback(ROBOT, "client", &[], &[ep.replace("tls/", "tcp/")])
        .open()
        .await;
    assert!(plain.is_err(), "joined the TLS port in plain TCP");
    let other_ca = mesh_as(Some(&foreign), &ep, "mppi").open().await;
    assert!(other_ca.is_err(), "joined with another lab's certificate");

    // A valid certificate of the wrong identity: the logger's.
    let intruder = join(&dir, &ep, "logger").await;
    let states: TypedSubscriber<msg::PushState> =
        TypedSubscriber::declare(&operator, keys::stream(ROBOT, Stream::State))
            .await
            .unwrap();
    // It cannot drive: the robot stays where it is while the intruder commands 0.3 m/s.
    let (intruder_drive, (x0, x1, vmax)) =
        tokio::join!(drive(&intruder, 0.3, 2.0), robot_motion(&states, 2.0));
    let () = intruder_drive;
    assert!(x0.is_finite(), "states arrive");
    assert!(
        (x1 - x0).abs() < 1e-6 && vmax < 1e-6,
        "the intruder moved the robot: x {x0} -> {x1}, |v| up to {vmax}"
    );
    // The controller's identity can (the positive control).
    let controller = join(&dir, &ep, "mppi").await;
    let ((), (x0, x1, _)) = tokio::join!(drive(&controller, 0.3, 2.0), robot_motion(&states, 2.0));
    assert!(x1 - x0 > 0.1, "the controller drives: x {x0} -> {x1}");

    // It cannot declare the controller's liveliness token (what the bridge follows).
    let fake_token = intruder
        .liveliness()
        .declare_token(keys::alive_token(ROBOT, "mppi-twin", "x"))
        .await;
    drop(fake_token);
    let _mppi_token = intruder
        .liveliness()
        .declare_token(keys::alive_token(ROBOT, "mppi", "intruder"))
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert!(
        !alive(&operator, "mppi").await,
        "the intruder's mppi token is seen"
    );
    let _real = controller
        .liveliness()
        .declare_token(keys::alive_token(ROBOT, "mppi", "controller"))
        .await
        .unwrap();
    let start = Instant::now();
    while !alive(&operator, "mppi").await && start.elapsed() < Duration::from_secs(5) {}
    assert!(
        alive(&operator, "mppi").await,
        "the controller's token is seen"
    );

    // It cannot reset the simulator: no reply, and the episode goes on.
    let reset_key = keys::stream(ROBOT, Stream::SimReset);
    let request = msg::ResetRequest {
        header: Some(msg::Header::default()),
        seed: 7,
        ..Default::default()
    };
    let refused: Result<msg::ResetReply, _> =
        push_node::query(&intruder, &reset_key, &request, Duration::from_secs(2)).await;
    assert!(
        matches!(refused, Err(push_node::NodeError::NoReply { .. })),
        "the intruder's reset got an answer: {refused:?}"
    );
    let episode = |s: Option<push_node::Received<msg::PushState>>| s.map(|s| s.msg.episode);
    while states.try_recv().is_some() {}
    let before = episode(states.recv_timeout(Duration::from_secs(1)).await);
    let reply: msg::ResetReply =
        push_node::query(&operator, &reset_key, &request, Duration::from_secs(5))
            .await
            .unwrap();
    assert!(reply.error.is_empty(), "{}", reply.error);
    assert_ne!(
        Some(reply.episode),
        before,
        "the operator's reset started a new episode"
    );

    // It cannot serve rollouts: a query reaches only the model server's queryable.
    let rollout = keys::model_rollout("fake");
    let _fake = intruder.declare_queryable(&rollout).await.unwrap();
    let replies = operator
        .get(&rollout)
        .timeout(Duration::from_secs(1))
        .await
        .unwrap();
    assert!(
        replies.recv_async().await.is_err(),
        "a query reached the intruder's queryable"
    );
    let server = join(&dir, &ep, "model-server").await;
    let queryable = server.declare_queryable(&rollout).await.unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    let replies = operator
        .get(&rollout)
        .timeout(Duration::from_secs(2))
        .await
        .unwrap();
    let q = tokio::time::timeout(Duration::from_secs(2), queryable.recv_async())
        .await
        .expect("the model server's queryable is queried")
        .unwrap();
    q.reply(&rollout, "ok").await.unwrap();
    drop(q);
    assert!(
        replies.recv_async().await.is_ok(),
        "the model server answers"
    );

    // It cannot change the goal: the controller, subscribed to it, hears nothing.
    let goals: TypedSubscriber<msg::Goal> =
        TypedSubscriber::declare(&controller, keys::stream(ROBOT, Stream::Goal))
            .await
            .unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    let goal = msg::Goal {
        header: Some(msg::Header::default()),
        x: 9.0,
        y: 9.0,
        tolerance: 0.0,
    };
    let put_goal = |s: Session| {
        let goal = goal.clone();
        async move {
            let p: TypedPublisher<msg::Goal> = TypedPublisher::declare(
                &s,
                keys::stream(ROBOT, Stream::Goal),
                push_node::Qos::Reliable,
            )
            .await
            .unwrap();
            tokio::time::sleep(Duration::from_millis(300)).await;
            for _ in 0..5 {
                p.put(&goal).await.unwrap();
            }
        }
    };
    put_goal(intruder.clone()).await;
    assert!(
        goals.recv_timeout(Duration::from_secs(1)).await.is_none(),
        "the intruder's goal reached the controller"
    );
    put_goal(operator.clone()).await;
    assert!(
        goals.recv_timeout(Duration::from_secs(2)).await.is_some(),
        "the operator's goal reaches the controller"
    );

    // The router said what it refused, with the identity and the key: the logger's puts on
    // cmd_vel and goal, and the links of the other lab's certificate and of no certificate.
    tokio::time::sleep(Duration::from_millis(500)).await;
    let denied = "the mesh's policy denied this";
    let cmd_key = format!("key={}", keys::stream(ROBOT, Stream::CmdVel));
    let goal_key = format!("key={}", keys::stream(ROBOT, Stream::Goal));
    for key in [&cmd_key, &goal_key] {
        let lines = router_lines(&base, &[denied, "identity=logger", key]);
        assert!(
            !lines.is_empty(),
            "no refusal line for the logger on {key} in {}:\n{}",
            base.join("router.log").display(),
            std::fs::read_to_string(base.join("router.log")).unwrap_or_default()
        );
    }
    assert!(
        router_lines(&base, &[denied, "identity=operator"]).is_empty(),
        "the operator was denied something"
    );
    for l in router_lines(&base, &["push_node::secure"]) {
        println!("router: {l}");
    }
    let refused = router_lines(&base, &["refused a TLS link"]);
    assert!(
        refused.iter().any(|l| l.contains("CA")),
        "no line for the other lab's certificate: {refused:?}"
    );
    let _ = std::fs::remove_dir_all(&base);
}

/// Twist frames with a non-zero command that reach the robot's ROS side.
type Moving = std::sync::Arc<std::sync::atomic::AtomicU64>;

async fn ros_side(ros_ep: &str) -> (Session, push_node::zenoh::pubsub::Subscriber<()>, Moving) {
    // The robot's own Zenoh router (plain, as rmw_zenoh's is): the bridge's second session.
    let ros = MeshArgs::loopback(ROBOT, "peer", &[ros_ep.to_string()], &[])
        .open()
        .await
        .unwrap();
    let moving: Moving = Default::default();
    let sink = moving.clone();
    let sub = ros
        .declare_subscriber("a200_0000/cmd_vel")
        .callback(move |s| {
            let t = push_husky_bridge::ros::from_cdr::<push_husky_bridge::ros::Twist>(
                &s.payload().to_bytes(),
            );
            if t.is_ok_and(|t| t.linear.x != 0.0 || t.angular.z != 0.0) {
                sink.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            }
        })
        .await
        .unwrap();
    (ros, sub, moving)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_bridge_obeys_only_the_controllers_certificate() {
    use std::sync::atomic::Ordering::Relaxed;
    let base = std::env::temp_dir().join(format!("push-secure-bridge-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    let dir = base.join("lab");
    certs(&dir);
    let (ep, _router) = secure_router(&base, &dir);
    let ros_ep = push_tests::endpoint();
    let (_ros, _sub, moving) = ros_side(&ros_ep).await;
    let mut bridge_args: Vec<String> = [
        "bridge",
        "--namespace",
        "/a200_0000",
        "--convention",
        "ros2dds",
        "--distro",
        "humble",
        "--ros-connect",
        &ros_ep,
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    bridge_args.extend(secure_flags(&dir, &ep, "client", None));
    let _bridge = Service::start(&bridge_args);
    let operator = join(&dir, &ep, "operator").await;
    assert!(
        push_node::wait_for_service(&operator, ROBOT, "bridge", Duration::from_secs(20)).await,
        "the bridge joined the secure mesh"
    );

    // The logger's certificate: the controller's token and commands, then a replayed command
    // stream. Not one moving frame on the ROS side.
    let intruder = join(&dir, &ep, "logger").await;
    let _token = intruder
        .liveliness()
        .declare_token(keys::alive_token(
            ROBOT,
            "mppi",
            &intruder.zid().to_string(),
        ))
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    drive(&intruder, 0.2, 1.5).await;
    let recording = base.join("commands.mcap");
    let mut rec = push_node::record::McapRecorder::create(&recording).unwrap();
    for i in 0..20u64 {
        let c = msg::VelocityCommand {
            header: Some(msg::Header {
                stamp_ns: i * 100_000_000,
                seq: i,
                frame_id: "robot".into(),
            }),
            v: 0.2,
            omega: 0.0,
        };
        let t = 1_000_000_000 + i * 100_000_000;
        rec.write(&keys::stream(ROBOT, Stream::CmdVel), &c, t, t)
            .unwrap();
    }
    rec.finish().unwrap();
    let mut replay_args = vec![
        "replay".to_string(),
        recording.display().to_string(),
        "--allow-commands".into(),
    ];
    replay_args.extend(secure_flags(&dir, &ep, "client", Some("logger")));
    let status = std::process::Command::new(push_tests::pushctl())
        .args(&replay_args)
        .status()
        .unwrap();
    assert!(
        status.success(),
        "the replay ran (its puts are dropped at the router)"
    );
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert_eq!(
        moving.load(Relaxed),
        0,
        "the bridge sent moving commands on the intruder's word"
    );

    // The controller's certificate: its token and commands move the robot.
    let controller = join(&dir, &ep, "mppi").await;
    let _real = controller
        .liveliness()
        .declare_token(keys::alive_token(
            ROBOT,
            "mppi",
            &controller.zid().to_string(),
        ))
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    drive(&controller, 0.2, 1.5).await;
    assert!(
        moving.load(Relaxed) > 0,
        "the bridge never obeyed the controller's certificate"
    );
    let _ = std::fs::remove_dir_all(&base);
}
