//! The model server answers rollout queries from another process over loopback; a malformed query
//! gets an error reply that says what is wrong, and the next good query is still answered.

use push_proto::keys;
use push_proto::msg;
use push_proto::node::{query, wait_for_service, NodeError};
use push_tests::{client, endpoint, listen_flags, Service};
use std::time::Duration;

fn request(k: u32, t: u32) -> msg::RolloutRequest {
    let h = Some(msg::Header::default());
    msg::RolloutRequest {
        header: h.clone(),
        model: "sim-box".into(),
        robot: Some(msg::RobotState {
            header: h.clone(),
            x: -0.655,
            y: 0.0,
            theta: 0.0,
            v: 0.2,
            omega: 0.0,
            covariance: vec![],
        }),
        object: Some(msg::ObjectState {
            header: h,
            x: 0.0,
            y: 0.0,
            theta: 0.0,
            vx: 0.2,
            vy: 0.0,
            omega: 0.0,
            covariance: vec![],
        }),
        samples: k,
        horizon: t,
        dt: 0.1,
        controls: (0..k * t)
            .flat_map(|i| [0.3f32, if i % 2 == 0 { 0.1 } else { -0.1 }])
            .collect(),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn model_server_serves_rollouts_across_processes() {
    let model_dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/trained/sim-box");
    let ep = endpoint();
    let mut args = vec!["model".to_string(), "serve".into(), model_dir.into()];
    args.extend(listen_flags("husky0", &ep));
    let _server = Service::start(&args);
    let session = client("husky0", &ep).await;
    assert!(
        wait_for_service(&session, "husky0", "model-server", Duration::from_secs(20)).await,
        "model server never came up"
    );
    let key = keys::model_rollout("sim-box");

    let good = request(8, 20);
    let reply: msg::RolloutReply = query(&session, &key, &good, Duration::from_secs(5))
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(reply.object_mean.len(), 8 * 20 * 3);
    assert_eq!(reply.robot.len(), 8 * 20 * 3);
    // Pushing forward at 0.3 m/s for 2 s moves the box forward, about as far as the robot.
    let x_end = reply.object_mean[(20 - 1) * 3];
    let robot_dx = reply.robot[(20 - 1) * 3] + 0.655;
    assert!(
        x_end > 0.3 && (x_end - robot_dx).abs() < 0.1,
        "box x {x_end}, robot moved {robot_dx}"
    );
    assert!(reply.object_var.iter().all(|v| *v >= 0.0));

    // Wrong sizes: the server says so.
    let mut bad = request(8, 20);
    bad.controls.truncate(10);
    match query::<_, msg::RolloutReply>(&session, &key, &bad, Duration::from_secs(5)).await {
        Err(NodeError::ReplyError { detail, .. }) => {
            assert!(detail.contains("controls"), "{detail}")
        }
        other => panic!("expected an error reply, got {other:?}"),
    }
    // Wrong model name and NaN controls.
    let mut wrong = request(2, 5);
    wrong.model = "other".into();
    match query::<_, msg::RolloutReply>(&session, &key, &wrong, Duration::from_secs(5)).await {
        Err(NodeError::ReplyError { detail, .. }) => {
            assert!(detail.contains("unknown model"), "{detail}")
        }
        other => panic!("expected an error reply, got {other:?}"),
    }
    let mut nan = request(2, 5);
    nan.controls[3] = f32::NAN;
    assert!(matches!(
        query::<_, msg::RolloutReply>(&session, &key, &nan, Duration::from_secs(5)).await,
        Err(NodeError::ReplyError { .. })
    ));

    // Still serving, and deterministic: the same query gives the same answer.
    let again: msg::RolloutReply = query(&session, &key, &good, Duration::from_secs(5))
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(again.object_mean, reply.object_mean);

    let info: msg::ModelInfo = query(
        &session,
        &keys::model_info("sim-box"),
        &msg::Header::default(),
        Duration::from_secs(5),
    )
    .await
    .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!((info.members, info.hidden.clone()), (3, vec![128; 4]));
    let _ = session.close().await;
}
