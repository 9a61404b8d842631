//! The baselines on the mesh: `pushctl baseline` puts Krivic et al. or the shipped SAC policy in the controller's
//! place beside the real-time simulator, as separate processes over loopback. It takes the MPPI
//! service's liveliness token, keys and episode rules: it pushes the box, every command is within
//! the robot's limits, and it ends the episode with the same event.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use push_node::{wait_for_service, TypedSubscriber};
use push_proto::keys::{self, Stream};
use push_proto::msg;
use push_tests::{client, endpoint, listen_flags, Service};
use std::time::{Duration, Instant};

fn connect_flags(robot: &str, ep: &str) -> Vec<String> {
    push_node::MeshArgs::loopback(robot, "client", &[], &[ep.to_string()]).to_flags()
}

/// Runs `pushctl baseline --method <method>` towards (1.5, 0) beside the real-time simulator;
/// returns (the end event if one came, how far the box moved along x, commands seen, the
/// diagnostics' controller name).
async fn push_with(
    method: &str,
    extra: &[&str],
) -> (Option<msg::EpisodeEvent>, f64, usize, String) {
    let robot = "basebot";
    let ep = endpoint();
    let mut sim_args = vec![
        "sim".to_string(),
        "--clock".into(),
        "realtime".into(),
        "--seed".into(),
        "1".into(),
    ];
    sim_args.extend(listen_flags(robot, &ep));
    let _sim = Service::start(&sim_args);
    let session = client(robot, &ep).await;
    let states: TypedSubscriber<msg::PushState> =
        TypedSubscriber::declare(&session, keys::stream(robot, Stream::State))
            .await
            .unwrap();
    let x0 = states
        .recv_timeout(Duration::from_secs(10))
        .await
        .unwrap_or_else(|| panic!("no state from the simulator"))
        .msg
        .object
        .map_or(f64::NAN, |o| o.x);
    let cmds: TypedSubscriber<msg::VelocityCommand> =
        TypedSubscriber::declare(&session, keys::stream(robot, Stream::CmdVel))
            .await
            .unwrap();
    let events: TypedSubscriber<msg::EpisodeEvent> =
        TypedSubscriber::declare(&session, keys::stream(robot, Stream::Events))
            .await
            .unwrap();
    let diags: TypedSubscriber<msg::ControllerDiagnostics> =
        TypedSubscriber::declare(&session, keys::stream(robot, Stream::MppiDiag))
            .await
            .unwrap();
    let mut args = vec![
        "baseline".to_string(),
        "--method".into(),
        method.into(),
        "--goal".into(),
        "1.5,0".into(),
    ];
    args.extend(extra.iter().map(|s| s.to_string()));
    args.extend(connect_flags(robot, &ep));
    let mut controller = Service::start(&args);
    // The controller's place: the token the bridge follows.
    assert!(wait_for_service(&session, robot, "mppi", Duration::from_secs(20)).await);
    let limits = push_models::kinematics::RobotLimits::default();
    let (mut n, mut end, mut name) = (0usize, None, String::new());
    let mut x1 = x0;
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(25) && end.is_none() {
        while let Some(c) = cmds.try_recv() {
            let (v, w) = (c.msg.v, c.msg.omega);
            assert!(v.is_finite() && w.is_finite(), "non-finite command");
            assert!(
                (limits.v_min - 1e-9..=limits.v_max + 1e-9).contains(&v)
                    && w.abs() <= limits.omega_max + 1e-9,
                "command ({v}, {w}) outside the limits"
            );
            n += 1;
        }
        while let Some(d) = diags.try_recv() {
            name = d.msg.controller.clone();
            let g = d.msg.goal.expect("the diagnostics carry the goal");
            assert_eq!((g.x, g.y), (1.5, 0.0));
        }
        // Drained every loop: a full queue would hold up the session's other samples.
        while let Some(st) = states.try_recv() {
            x1 = st.msg.object.map_or(x1, |o| o.x);
        }
        while let Some(e) = events.try_recv() {
            if e.msg.kind == msg::EventKind::GoalReached as i32
                || e.msg.kind == msg::EventKind::Timeout as i32
            {
                end = Some(e.msg);
            }
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let status = controller
        .terminate(Duration::from_secs(5))
        .unwrap_or_else(|| panic!("the baseline did not stop on SIGTERM"));
    assert!(status.success(), "{status}");
    let _ = session.close().await;
    (end, x1 - x0, n, name)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn krivic_pushes_to_the_goal_in_the_controllers_place() {
    let (end, moved, commands, name) = push_with("krivic", &[]).await;
    assert_eq!(name, "krivic");
    assert!(commands > 20, "{commands} commands");
    let end = end.unwrap_or_else(|| panic!("no end event; the box moved {moved:.2} m"));
    assert_eq!(end.kind, msg::EventKind::GoalReached as i32, "{end:?}");
    assert!(moved > 1.2, "the box moved {moved:.2} m");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_shipped_sac_policy_pushes_to_the_goal_in_the_controllers_place() {
    let policy = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/trained/sac-box");
    let (end, moved, commands, name) = push_with("sac", &["--policy", policy]).await;
    assert_eq!(name, "sac");
    assert!(commands > 20, "{commands} commands");
    let end = end.unwrap_or_else(|| panic!("no end event; the box moved {moved:.2} m"));
    assert_eq!(end.kind, msg::EventKind::GoalReached as i32, "{end:?}");
    assert!(moved > 1.2, "the box moved {moved:.2} m");
}
