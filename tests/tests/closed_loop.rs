//! The closed loop over the mesh: simulator, model server and MPPI as separate processes. Killing
//! the model server mid-episode makes the controller fall back to in-process rollouts within a
//! control period or so, without a panic, and the push goes on.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use push_node::{wait_for_service, TypedSubscriber};
use push_proto::keys::{self, Stream};
use push_proto::msg;
use push_tests::{client, endpoint, listen_flags, Service};
use std::time::{Duration, Instant};

fn connect_flags(robot: &str, ep: &str) -> Vec<String> {
    push_node::MeshArgs::loopback(robot, "client", &[], &[ep.to_string()]).to_flags()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn controller_falls_back_when_the_model_server_dies() {
    let robot = "loopbot";
    let model = push_tests::SIM_BOX_MODEL_DIR.to_string();
    let ep = endpoint();
    let mut sim_args = vec![
        "sim".to_string(),
        "--clock".into(),
        "realtime".into(),
        "--seed".into(),
        "2".into(),
    ];
    sim_args.extend(listen_flags(robot, &ep));
    let _sim = Service::start(&sim_args);
    let session = client(robot, &ep).await;
    let mut server_args = vec!["model".to_string(), "serve".into(), model.clone()];
    server_args.extend(connect_flags(robot, &ep));
    let mut server = Service::start(&server_args);
    assert!(wait_for_service(&session, robot, "model-server", Duration::from_secs(20)).await);
    // K = 256 and T = 30 instead of 512 and 40: the model server answers within the controller's
    // 70 ms budget with room to spare while the simulator, the server and the controller share
    // the 2 cores of a CI machine (at 512 × 30 a busy machine now and then let every early query
    // time out, and the test failed before it had killed anything). What is tested does not
    // depend on K or T.
    let mut mppi_args = vec![
        "mppi".to_string(),
        "--goal".into(),
        "4,0".into(),
        "--remote-model".into(),
        "sim-box".into(),
        "--model".into(),
        model,
        "--samples".into(),
        "256".into(),
        "--horizon".into(),
        "30".into(),
    ];
    mppi_args.extend(connect_flags(robot, &ep));
    let mut mppi = Service::start(&mppi_args);
    assert!(wait_for_service(&session, robot, "mppi", Duration::from_secs(20)).await);
    let diags: TypedSubscriber<msg::ControllerDiagnostics> =
        TypedSubscriber::declare(&session, keys::stream(robot, Stream::MppiDiag))
            .await
            .unwrap_or_else(|e| panic!("{e}"));
    let states: TypedSubscriber<msg::PushState> =
        TypedSubscriber::declare(&session, keys::stream(robot, Stream::State))
            .await
            .unwrap_or_else(|e| panic!("{e}"));

    // Remote rollouts first.
    let mut remote = 0;
    let start = Instant::now();
    while remote < 5 && start.elapsed() < Duration::from_secs(20) {
        if let Some(d) = diags.recv_timeout(Duration::from_secs(1)).await {
            remote += (d.msg.rollout_source == "remote") as i32;
        }
    }
    assert!(remote >= 5, "the controller never used the model server");
    let x_before = states
        .recv_timeout(Duration::from_secs(1))
        .await
        .and_then(|s| s.msg.object.map(|o| o.x))
        .unwrap_or(f64::NAN);

    server.kill9();
    let killed = Instant::now();
    let mut local_after = None;
    while killed.elapsed() < Duration::from_secs(5) {
        if let Some(d) = diags.recv_timeout(Duration::from_millis(500)).await {
            if d.msg.rollout_source == "local" {
                local_after = Some(killed.elapsed());
                break;
            }
        }
    }
    let local_after = local_after.unwrap_or_else(|| panic!("no in-process fallback within 5 s"));
    // Zenoh notices a dead peer by the failed query (its budget is 70 ms) or the closed link.
    assert!(
        local_after < Duration::from_millis(1500),
        "fallback took {local_after:?}"
    );
    // The push goes on.
    let mut local = 0;
    while local < 10 {
        let d = diags
            .recv_timeout(Duration::from_secs(12))
            .await
            .unwrap_or_else(|| panic!("controller stopped publishing"));
        local += (d.msg.rollout_source == "local") as i32;
    }
    while states.try_recv().is_some() {}
    let x_after = states
        .recv_timeout(Duration::from_secs(1))
        .await
        .and_then(|s| s.msg.object.map(|o| o.x))
        .unwrap_or(f64::NAN);
    assert!(
        x_after > x_before + 0.1,
        "box x {x_before} -> {x_after}: the push did not go on"
    );
    assert!(
        mppi.child.try_wait().ok().flatten().is_none(),
        "the controller exited"
    );
    let status = mppi
        .terminate(Duration::from_secs(5))
        .unwrap_or_else(|| panic!("mppi did not stop on SIGTERM"));
    assert!(status.success(), "{status}");
    let _ = session.close().await;
}
