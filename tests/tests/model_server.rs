//! The model server answers rollout queries from another process over loopback; a malformed query
//! gets an error reply that says what is wrong, and the next good query is still answered.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use push_node::{query, send_query, NodeError};
use push_proto::keys;
use push_proto::msg;
use push_tests::{rollout_query, start_model_server, SIM_BOX_MODEL_DIR};
use std::time::Duration;

/// A remote rollout is the in-process one, bit for bit, in f32 and in bf16 (on this CPU's
/// kernels for each: the request names its precision, and one server serves both), also when
/// the controller's world is not the server's: the request carries the physics (substeps and
/// limits), and the server uses them.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn remote_rollout_equals_the_in_process_one_bit_for_bit() {
    use push_models::inference::{Precision, Predictor};
    let (ensemble, _) = push_models::ensemble::load(std::path::Path::new(SIM_BOX_MODEL_DIR))
        .unwrap_or_else(|e| panic!("{e}"));
    // The server's own world is the default one (12 substeps, 0.5 m/s), its precision bf16.
    let (_server, session) = start_model_server(&[]).await;
    for precision in [Precision::F32, Precision::Bf16] {
        let predictor = Predictor::new(&ensemble, precision);
        remote_equals_local(&predictor, &session).await;
        scored_remotely_equals_scored_in_process(&predictor, &session, false).await;
    }
    // The context sent ahead of the cycles: the same scores, and no query carries it.
    let predictor = Predictor::new(&ensemble, Precision::F32);
    scored_remotely_equals_scored_in_process(&predictor, &session, true).await;
    let _ = session.close().await;
}

async fn remote_equals_local(
    predictor: &push_models::inference::Predictor,
    session: &push_node::zenoh::Session,
) {
    use push_models::kinematics::RobotLimits;
    use push_models::rollout::{rollout, RolloutSpec};
    use push_models::{ObjectState, Pose2, RobotState};
    let robot = RobotState {
        pose: Pose2::new(-0.655, 0.02, 0.05),
        v: 0.2,
        omega: 0.01,
    };
    let object = ObjectState {
        pose: Pose2::new(0.0, 0.0, 0.0),
        ..ObjectState::default()
    };
    // Controls that hit the limits below, so a server that used its own limits would differ.
    let (k, t) = (64usize, 20usize);
    let controls: Vec<f32> = (0..k * t)
        .flat_map(|i| {
            [
                0.1 + 0.4 * ((i % 7) as f32 / 6.0),
                0.4 * ((i % 5) as f32 - 2.0) / 2.0,
            ]
        })
        .collect();
    for (substeps, v_max) in [(12usize, 0.5), (5, 0.3)] {
        let spec = RolloutSpec {
            samples: k,
            horizon: t,
            dt: 0.1,
            substeps,
            limits: RobotLimits {
                v_max,
                omega_max: 0.3,
                ..RobotLimits::default()
            },
        };
        let local = rollout(predictor, &robot, &object, &controls, &spec);
        let request = push_node::convert::rollout_request_to_msg(
            msg::Header::default(),
            "sim-box",
            &robot,
            &object,
            &spec,
            controls.clone(),
        );
        let mut request = request;
        request.precision = push_node::convert::precision_to_msg(predictor.precision()).into();
        let reply: msg::RolloutReply = query(
            session,
            &keys::model_rollout("sim-box"),
            &request,
            Duration::from_secs(10),
        )
        .await
        .unwrap_or_else(|e| panic!("{e}"));
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<u32>>();
        assert_eq!(
            bits(&reply.robot),
            bits(&local.robot),
            "robot poses, {substeps} substeps"
        );
        assert_eq!(
            bits(&reply.object_mean),
            bits(&local.object_mean),
            "object means, {substeps} substeps"
        );
        assert_eq!(
            bits(&reply.object_var),
            bits(&local.object_var),
            "object variances, {substeps} substeps, {}",
            predictor.kernel_name()
        );
    }
}

/// Sends a scoring context ahead (`push/model/sim-box/context`): the server's acknowledgement.
async fn send_ahead(
    session: &push_node::zenoh::Session,
    upload: &msg::ContextUpload,
) -> msg::ContextAck {
    query(
        session,
        &keys::model_context("sim-box"),
        upload,
        Duration::from_secs(20),
    )
    .await
    .unwrap_or_else(|e| panic!("{e}"))
}

/// The controller's own query (its cycle's noise, not its controls; scored on the server against
/// its scoring context, a corridor included) comes back with the scores the controller computes
/// in-process from its own rollouts, bit for bit, at K = 1024, T = 20 in a reply of at most
/// 100 KB; the second cycle refers to the context by id only. With `ahead` the context goes to
/// the server before the first cycle (`push/model/<name>/context`, as the controller sends a new
/// corridor's between cycles), and no query carries it.
async fn scored_remotely_equals_scored_in_process(
    predictor: &push_models::inference::Predictor,
    session: &push_node::zenoh::Session,
    ahead: bool,
) {
    use prost::Message;
    use push_controller::service::{
        ControlLoop, CorridorUpdate, CycleStep, LoopInputs, ServiceConfig,
    };
    use push_controller::MppiConfig;
    use push_models::corridor::{resample_path, CorridorField};
    use push_models::grid::GridGeometry;
    use push_models::kinematics::RobotLimits;
    use push_models::rollout::rollout;
    use push_node::convert::{object_to_msg, robot_to_msg};
    use push_node::Received;
    use std::sync::Arc;
    let goal = [4.0, 1.0];
    let limits = RobotLimits {
        v_max: 0.4,
        ..RobotLimits::default()
    };
    let cfg = ServiceConfig {
        mppi: MppiConfig {
            samples: 1024,
            horizon: 20,
            ..MppiConfig::default()
        },
        rules: push_controller::episode::EpisodeRules::default(),
        remote_model: Some("sim-box".into()),
        goal: Some(goal),
        state_timeout: 10.0,
        substeps: 12,
        limits,
        geometry: push_models::world::PushGeometry::default(),
        deadline: push_controller::deadline::DeadlineConfig {
            adaptive: false,
            ..Default::default()
        },
        envelope: push_models::envelope::Envelope::default(),
        precision: Some(predictor.precision()),
    };
    let geometry = GridGeometry {
        resolution: 0.05,
        width: 120,
        height: 60,
        origin: [-1.0, -1.0],
    };
    let mut points = resample_path(&[[0.0, 0.0], [2.0, 0.0], [4.0, 1.0]], 0.1);
    points.iter_mut().for_each(|p| p.radius = 0.6);
    let field = Arc::new(CorridorField::new(geometry, points, 2.0));
    let mut core = ControlLoop::new(&cfg);
    let corridor = CorridorUpdate {
        field: Some(field.clone()),
        blocked: false,
        goal: Some(goal),
    };
    if ahead {
        let (id, context) = core
            .context_ahead(Some(goal), &corridor)
            .expect("a context to send ahead");
        let upload = msg::ContextUpload {
            header: Some(msg::Header::default()),
            context_id: id,
            context: Some(context.clone()),
            client: "test".into(),
        };
        let ack = send_ahead(session, &upload).await;
        assert_eq!((ack.context_id, ack.error.as_str()), (id, ""));
        core.context_held(id);
        // A context the server cannot build is refused with the reason, and not held.
        let mut bad = context;
        if let Some(c) = bad.corridor.as_mut() {
            c.nearest.truncate(3);
        }
        let refused = send_ahead(
            session,
            &msg::ContextUpload {
                context_id: id + 1,
                context: Some(bad),
                ..upload
            },
        )
        .await;
        assert!(refused.error.contains("nearest"), "{}", refused.error);
    }
    // Four cycles: the server draws each next cycle's noise ahead after its reply, and the
    // controller draws its own ahead after cycles 0 and 2 (as its loop does in the idle time
    // after a command) and not after 1: bit for bit the same either way.
    for cycle in 0..4u64 {
        let robot = push_models::RobotState {
            pose: push_models::Pose2::new(-0.655 + 0.05 * cycle as f64, 0.02, 0.05),
            v: 0.2,
            omega: 0.01,
        };
        let object = push_models::ObjectState::at_rest(push_models::Pose2::new(
            0.05 * cycle as f64,
            0.0,
            0.0,
        ));
        let now = push_node::now_ns();
        let h = msg::Header {
            stamp_ns: now,
            seq: cycle,
            frame_id: "world".into(),
        };
        let state = Received {
            key: "push/husky0/state".into(),
            msg: msg::PushState {
                header: Some(h.clone()),
                robot: Some(robot_to_msg(&robot, h.clone())),
                object: Some(object_to_msg(&object, h.clone())),
                contact: None,
                episode: 1,
            },
            received_ns: now,
            source: None,
        };
        let job = match core.begin(LoopInputs {
            now_ns: now,
            state: Some(state),
            goal: Some(goal),
            corridor: (1, Some(corridor.clone())),
            server_alive: true,
            planner_alive: false,
        }) {
            CycleStep::Rollout(job) => job,
            other => panic!("expected a rollout, got {other:?}"),
        };
        let request = core.rollout_request(&job, "sim-box", h);
        assert_eq!(
            request.scoring.as_ref().map(|s| s.context.is_some()),
            Some(cycle == 0 && !ahead),
            "the context goes once, and not at all when it went ahead"
        );
        if cycle >= 1 {
            assert!(request.encoded_len() < 2_000, "{} B", request.encoded_len());
        }
        // As the controller's loop: the query goes first, the samples are drawn while the
        // server computes.
        let pending = send_query::<_, msg::RolloutReply>(
            session,
            &keys::model_rollout("sim-box"),
            &request,
            Duration::from_secs(20),
        )
        .await
        .unwrap_or_else(|e| panic!("{e}"));
        core.draw();
        let reply = pending.reply().await.unwrap_or_else(|e| panic!("{e}"));
        assert!(
            reply.encoded_len() <= 100_000,
            "reply of {} B",
            reply.encoded_len()
        );
        let remote = core.check_reply(reply).unwrap_or_else(|e| panic!("{e}"));
        let out = rollout(
            predictor,
            &job.robot,
            &job.object,
            core.mppi().sampled(),
            &core.mppi().spec(cfg.substeps),
        );
        let local = core.mppi().score(&job.object, &out, goal);
        assert_eq!(remote.costs.len(), 1024);
        assert!(
            remote
                .costs
                .iter()
                .zip(&local.costs)
                .all(|(a, b)| a.to_bits() == b.to_bits()),
            "costs, cycle {cycle}, {}",
            predictor.kernel_name()
        );
        assert_eq!(remote, local, "scores, cycle {cycle}");
        // The corridor terms counted: the context reached the server.
        let corridor_term = local
            .terms
            .iter()
            .find(|t| t.name == "corridor_object")
            .map_or(0.0, |t| t.max);
        assert!(corridor_term > 0.0);
        core.apply(remote);
        if cycle % 2 == 0 {
            core.draw_ahead();
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn model_server_serves_rollouts_across_processes() {
    let (_server, session) = start_model_server(&[]).await;
    let key = keys::model_rollout("sim-box");

    let good = rollout_query(8, 20);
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
    // The only client, one query at a time: it never waits behind another query.
    assert_eq!(reply.queued_behind_ms, 0.0);

    // Wrong sizes: the server says so.
    let mut bad = rollout_query(8, 20);
    bad.controls.truncate(10);
    match query::<_, msg::RolloutReply>(&session, &key, &bad, Duration::from_secs(5)).await {
        Err(NodeError::ReplyError { detail, .. }) => {
            assert!(detail.contains("controls"), "{detail}")
        }
        other => panic!("expected an error reply, got {other:?}"),
    }
    // A finite but absurd start state: an error that names it, not infinities.
    let mut absurd = rollout_query(2, 5);
    if let Some(r) = absurd.robot.as_mut() {
        r.x = 1e300;
    }
    match query::<_, msg::RolloutReply>(&session, &key, &absurd, Duration::from_secs(5)).await {
        Err(NodeError::ReplyError { detail, .. }) => {
            assert!(detail.contains("robot.x"), "{detail}")
        }
        other => panic!("expected an error reply, got {other:?}"),
    }
    // Wrong model name and NaN controls.
    let mut wrong = rollout_query(2, 5);
    wrong.model = "other".into();
    match query::<_, msg::RolloutReply>(&session, &key, &wrong, Duration::from_secs(5)).await {
        Err(NodeError::ReplyError { detail, .. }) => {
            assert!(detail.contains("unknown model"), "{detail}")
        }
        other => panic!("expected an error reply, got {other:?}"),
    }
    let mut nan = rollout_query(2, 5);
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

/// A flood from one client does not starve another: 200 concurrent K = 512, T = 40 queries
/// from "flood" are refused at once past the client's share (with "busy" in the error), while
/// a controller's queries, sent during the flood, are all served. A query that waited in the
/// queue past its client's budget is dropped with "expired", not computed. The server answers
/// normally after.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_flood_from_one_client_is_refused_while_another_is_served() {
    let (_server, session) = start_model_server(&[]).await;
    let key = keys::model_rollout("sim-box");
    let mut flood_query = rollout_query(512, 40);
    flood_query.client = "flood".into();
    let flood_query = std::sync::Arc::new(flood_query);
    let flood: Vec<_> = (0..200)
        .map(|_| {
            let (s, q, key) = (session.clone(), flood_query.clone(), key.clone());
            tokio::spawn(async move {
                let started = std::time::Instant::now();
                let r: Result<msg::RolloutReply, NodeError> =
                    query(&s, &key, &*q, Duration::from_secs(60)).await;
                (r, started.elapsed())
            })
        })
        .collect();
    // The controller: 5 queries one after another while the flood is queued.
    let mut ctl = rollout_query(64, 20);
    ctl.client = "controller".into();
    let mut behind = Vec::new();
    for i in 0..5 {
        let reply: Result<msg::RolloutReply, _> =
            query(&session, &key, &ctl, Duration::from_secs(20)).await;
        let reply = reply.unwrap_or_else(|e| panic!("controller query {i}: {e}"));
        assert_eq!(reply.object_mean.len(), 64 * 20 * 3);
        assert!(reply.batch_size >= 1);
        assert!((0.0..=reply.queue_ms).contains(&reply.queued_behind_ms));
        behind.push(reply.queued_behind_ms);
    }
    // The server computes the flood's queries one at a time, each tens of ms: the controller's
    // queries wait behind them, and the server says how long.
    assert!(
        behind.iter().any(|&b| b > 1.0),
        "waits behind the flood: {behind:?}"
    );
    // A query with a budget of 1 ms behind the flood's queries in flight: dropped, not served.
    let mut hurried = rollout_query(64, 20);
    hurried.client = "hurried".into();
    hurried.budget_ms = 1.0;
    let flood_again: Vec<_> = (0..2)
        .map(|_| {
            let (s, q, key) = (session.clone(), flood_query.clone(), key.clone());
            tokio::spawn(async move {
                let _: Result<msg::RolloutReply, NodeError> =
                    query(&s, &key, &*q, Duration::from_secs(60)).await;
            })
        })
        .collect();
    tokio::time::sleep(Duration::from_millis(20)).await;
    let r: Result<msg::RolloutReply, _> =
        query(&session, &key, &hurried, Duration::from_secs(20)).await;
    match r {
        Err(NodeError::ReplyError { detail, .. }) => {
            assert!(detail.contains("expired"), "{detail}")
        }
        other => panic!("expected an expired query, got {other:?}"),
    }
    let (mut served, mut refused) = (0, 0);
    for f in flood {
        match f.await.unwrap() {
            (Ok(_), _) => served += 1,
            (Err(NodeError::ReplyError { detail, .. }), _) if detail.contains("busy") => {
                refused += 1
            }
            (Err(e), _) => panic!("flood query: {e}"),
        }
    }
    for f in flood_again {
        f.await.unwrap();
    }
    assert_eq!(served + refused, 200);
    assert!(refused >= 150, "only {refused} of 200 refused");
    assert!(
        served >= 2,
        "the flood's own share is served too ({served})"
    );
    let after: msg::RolloutReply = query(&session, &key, &ctl, Duration::from_secs(20))
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(after.object_mean.len(), 64 * 20 * 3);
}
