//! Safety invariants across processes: the MPPI service given a goal no robot can reach (1e308 m
//! away) never publishes a non-finite or out-of-limit command: it stops the robot, says why once in
//! `events`, and pushes again as soon as a sane goal arrives.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use push_node::{now_ns, wait_for_service, Qos, Sequencer, TypedPublisher, TypedSubscriber};
use push_proto::keys::{self, Stream};
use push_proto::msg;
use push_tests::{client, endpoint, listen_flags, Service};
use std::time::{Duration, Instant};

const MODEL_DIR: &str = push_tests::SIM_BOX_MODEL_DIR;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_absurd_goal_stops_the_robot_with_a_reason_and_a_sane_one_moves_it_again() {
    let robot = "safebot";
    let ep = endpoint();
    let mut sim = vec!["sim".to_string(), "--clock".into(), "realtime".into()];
    sim.extend(listen_flags(robot, &ep));
    let _sim = Service::start(&sim);
    let session = client(robot, &ep).await;
    assert!(wait_for_service(&session, robot, "sim", Duration::from_secs(20)).await);
    let mut mppi = vec![
        "mppi".to_string(),
        "--model".into(),
        MODEL_DIR.into(),
        "--samples".into(),
        "64".into(),
        "--horizon".into(),
        "10".into(),
    ];
    mppi.extend(
        push_node::MeshArgs::loopback(robot, "client", &[], std::slice::from_ref(&ep)).to_flags(),
    );
    let _mppi = Service::start(&mppi);
    assert!(wait_for_service(&session, robot, "mppi", Duration::from_secs(20)).await);
    let cmds: TypedSubscriber<msg::VelocityCommand> =
        TypedSubscriber::declare(&session, keys::stream(robot, Stream::CmdVel))
            .await
            .unwrap();
    let events: TypedSubscriber<msg::EpisodeEvent> =
        TypedSubscriber::declare(&session, keys::stream(robot, Stream::Events))
            .await
            .unwrap();
    let goal_pub: TypedPublisher<msg::Goal> =
        TypedPublisher::declare(&session, keys::stream(robot, Stream::Goal), Qos::Reliable)
            .await
            .unwrap();
    let mut seq = Sequencer::default();
    let goal = |seq: &mut Sequencer, x: f64| msg::Goal {
        header: Some(seq.header(now_ns(), "world")),
        x,
        y: 0.0,
        tolerance: 0.0,
    };
    // Commands and refusals over `secs` seconds.
    async fn watch(
        cmds: &TypedSubscriber<msg::VelocityCommand>,
        events: &TypedSubscriber<msg::EpisodeEvent>,
        secs: f64,
    ) -> (Vec<(f64, f64)>, Vec<msg::EpisodeEvent>) {
        let (mut c, mut e) = (Vec::new(), Vec::new());
        let start = Instant::now();
        while start.elapsed().as_secs_f64() < secs {
            while let Some(m) = cmds.try_recv() {
                c.push((m.msg.v, m.msg.omega));
            }
            while let Some(m) = events.try_recv() {
                e.push(m.msg);
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        (c, e)
    }
    goal_pub.put(&goal(&mut seq, 1e308)).await.unwrap();
    let (c, e) = watch(&cmds, &events, 2.0).await;
    assert!(
        c.len() >= 5,
        "the controller kept commanding: {} commands",
        c.len()
    );
    assert!(
        c.iter().all(|(v, w)| *v == 0.0 && *w == 0.0),
        "only stops: {c:?}"
    );
    let refusals: Vec<_> = e
        .iter()
        .filter(|e| e.kind == msg::EventKind::Refused as i32)
        .collect();
    assert_eq!(refusals.len(), 1, "one event for the cause: {e:?}");
    assert!(
        refusals[0].detail.contains("goal.x"),
        "{}",
        refusals[0].detail
    );
    // A sane goal: it pushes again at once, within the limits.
    goal_pub.put(&goal(&mut seq, 3.0)).await.unwrap();
    let (c, _) = watch(&cmds, &events, 2.0).await;
    assert!(
        c.iter().all(|(v, w)| v.is_finite()
            && w.is_finite()
            && *v <= 0.5 + 1e-9
            && w.abs() <= 0.5 + 1e-9),
        "{c:?}"
    );
    assert!(c.iter().any(|(v, _)| *v > 0.05), "it moves again: {c:?}");
    let _ = session.close().await;
}

/// A service's log written to a pipe carries no colour codes, and an unknown world names the
/// known ones, before the service says it started (it never joins the mesh).
#[test]
fn logs_to_a_pipe_are_plain_text_and_an_unknown_world_lists_the_built_in_ones() {
    let out = std::process::Command::new(push_tests::pushctl())
        .args(["sim", "--world", "obstacles-9", "--multicast", "false"])
        .args(["--listen", &endpoint()])
        .env("RUST_BACKTRACE", "0")
        .env("RUST_LOG", "info")
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("built in: default, obstacles-1, obstacles-2"),
        "{stderr}"
    );
    assert!(stderr.starts_with("error: "), "one error line: {stderr}");
    assert!(!stderr.contains("node started"), "{stderr}");
    assert!(!stderr.contains('\u{1b}'), "no ANSI codes: {stderr:?}");
}
