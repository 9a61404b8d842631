//! The logger on a real loopback mesh: every message recorded byte for byte, in order, on its
//! key's channel with its type's schema; unknown payloads as raw bytes; rotation by size.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use push_logger::{run, LoggerConfig};
use push_node::record::read_messages;
use push_node::{free_loopback_endpoint, MeshArgs, Node, Qos, TypedPublisher};
use push_proto::descriptor::Named;
use push_proto::msg;
use std::time::Duration;

async fn record(
    cfg_for: impl FnOnce(&str) -> LoggerConfig,
    n: u64,
) -> (push_logger::LoggerStats, Vec<Vec<u8>>, Vec<Vec<u8>>) {
    let endpoint = free_loopback_endpoint().unwrap_or_else(|e| panic!("{e}"));
    let publisher = Node::start(
        &MeshArgs::loopback("logbot", "peer", std::slice::from_ref(&endpoint), &[]),
        "pub",
    )
    .await
    .unwrap_or_else(|e| panic!("{e}"));
    let logger_node = Node::start(
        &MeshArgs::loopback("logbot", "peer", &[], std::slice::from_ref(&endpoint)),
        "logger",
    )
    .await
    .unwrap_or_else(|e| panic!("{e}"));
    let cfg = cfg_for("logbot");
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let (ready_tx, ready_rx) = tokio::sync::oneshot::channel::<()>();
    let logger = tokio::spawn(async move {
        let r = run(
            &logger_node,
            cfg,
            async {
                let _ = stop_rx.await;
            },
            move || {
                let _ = ready_tx.send(());
            },
        )
        .await;
        let _ = logger_node.close().await;
        r
    });
    ready_rx.await.unwrap_or_else(|e| panic!("{e}"));
    tokio::time::sleep(Duration::from_millis(500)).await; // subscriptions propagate
    let cmds: TypedPublisher<msg::VelocityCommand> = TypedPublisher::declare(
        publisher.session(),
        "push/logbot/cmd_vel".into(),
        Qos::Reliable,
    )
    .await
    .unwrap_or_else(|e| panic!("{e}"));
    let goals: TypedPublisher<msg::Goal> = TypedPublisher::declare(
        publisher.session(),
        "push/logbot/goal".into(),
        Qos::Reliable,
    )
    .await
    .unwrap_or_else(|e| panic!("{e}"));
    let (mut sent_cmds, mut sent_raw) = (Vec::new(), Vec::new());
    for i in 0..n {
        let c = msg::VelocityCommand {
            header: Some(msg::Header {
                stamp_ns: 1_000 + i,
                seq: i,
                frame_id: "robot".into(),
            }),
            v: i as f64 * 1e-3,
            omega: 0.5,
        };
        cmds.put(&c).await.unwrap_or_else(|e| panic!("{e}"));
        sent_cmds.push(prost::Message::encode_to_vec(&c));
        if i % 10 == 0 {
            goals
                .put(&msg::Goal {
                    header: None,
                    x: i as f64,
                    y: 0.0,
                    tolerance: 0.0,
                })
                .await
                .unwrap_or_else(|e| panic!("{e}"));
            let raw = format!("not protobuf {i}").into_bytes();
            publisher
                .session()
                .put("push/logbot/custom", raw.clone())
                .await
                .unwrap_or_else(|e| panic!("{e}"));
            sent_raw.push(raw);
        }
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    let _ = stop_tx.send(());
    let stats = logger
        .await
        .unwrap_or_else(|e| panic!("{e}"))
        .unwrap_or_else(|e| panic!("{e}"));
    let _ = publisher.close().await;
    (stats, sent_cmds, sent_raw)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn records_every_message_byte_for_byte_with_its_schema() {
    let out = std::env::temp_dir().join(format!("push-logger-{}.mcap", std::process::id()));
    let o = out.clone();
    let (stats, cmds, raws) = record(move |robot| LoggerConfig::for_robot(robot, o), 300).await;
    assert_eq!(stats.queue_drops, 0);
    assert_eq!(stats.received, stats.recorded);
    assert_eq!(
        stats.raw,
        raws.len() as u64,
        "unknown payloads are recorded raw and counted"
    );
    let back = read_messages(&out).unwrap_or_else(|e| panic!("{e}"));
    let got_cmds: Vec<&push_node::record::RecordedMessage> = back
        .iter()
        .filter(|m| m.topic == "push/logbot/cmd_vel")
        .collect();
    assert_eq!(got_cmds.len(), cmds.len());
    for (i, (m, sent)) in got_cmds.iter().zip(&cmds).enumerate() {
        assert_eq!(&m.data, sent, "command {i} byte for byte, in order");
        assert_eq!(m.schema, msg::VelocityCommand::FULL_NAME);
        assert_eq!(
            m.publish_time,
            1_000 + i as u64,
            "publish time from the header stamp"
        );
        assert_eq!(m.sequence, i as u32);
    }
    assert!(
        back.iter()
            .filter(|m| m.topic == "push/logbot/goal")
            .all(|m| m.schema == msg::Goal::FULL_NAME && m.publish_time == m.log_time),
        "no header: publish time = log time"
    );
    let raw: Vec<&Vec<u8>> = back
        .iter()
        .filter(|m| m.topic == "push/logbot/custom")
        .map(|m| &m.data)
        .collect();
    assert_eq!(raw, raws.iter().collect::<Vec<_>>());
    assert!(back
        .iter()
        .filter(|m| m.topic == "push/logbot/custom")
        .all(|m| m.schema.is_empty()));
    let _ = std::fs::remove_file(&out);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rotates_by_size_without_losing_messages() {
    let out = std::env::temp_dir().join(format!("push-logger-rot-{}.mcap", std::process::id()));
    let o = out.clone();
    let (stats, cmds, raws) = record(
        move |robot| LoggerConfig {
            rotate_bytes: Some(4_000),
            ..LoggerConfig::for_robot(robot, o)
        },
        400,
    )
    .await;
    assert!(stats.files.len() >= 3, "{:?}", stats.files);
    let mut total = 0;
    let mut cmd_bytes = Vec::new();
    for f in &stats.files {
        let msgs = read_messages(f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        total += msgs.len();
        cmd_bytes.extend(
            msgs.into_iter()
                .filter(|m| m.topic.ends_with("cmd_vel"))
                .map(|m| m.data),
        );
        let _ = std::fs::remove_file(f);
    }
    assert_eq!(total as u64, stats.recorded);
    assert_eq!(total, cmds.len() + 2 * raws.len());
    assert_eq!(
        cmd_bytes, cmds,
        "commands across the rotated files, in order"
    );
}
