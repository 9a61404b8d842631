//! Recordings across processes: `pushctl replay` reaches a subscriber in another process in order
//! and with the recorded spacing; a logger killed with SIGKILL leaves a file from which all but
//! about the last flush interval (1 s) reads back.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use push_node::record::{recover_messages, McapRecorder};
use push_node::{wait_for_service, MeshArgs, Qos, TypedPublisher, TypedSubscriber};
use push_proto::msg;
use push_tests::{endpoint, Service};
use std::time::{Duration, Instant};

fn goal(i: u64) -> msg::Goal {
    msg::Goal {
        header: Some(msg::Header {
            stamp_ns: i,
            seq: i,
            frame_id: "world".into(),
        }),
        x: i as f64,
        y: 0.0,
        tolerance: 0.0,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn replay_reaches_another_process_in_order_with_the_recorded_spacing() {
    let robot = "replaybot";
    let file = std::env::temp_dir().join(format!("push-replay-{}.mcap", std::process::id()));
    let (n, spacing_ms) = (60u64, 20u64);
    {
        let mut rec = McapRecorder::create(&file).unwrap_or_else(|e| panic!("{e}"));
        for i in 0..n {
            let t = 5_000_000_000 + i * spacing_ms * 1_000_000;
            rec.write(&format!("push/{robot}/goal"), &goal(i), t, t)
                .unwrap_or_else(|e| panic!("{e}"));
        }
        // A recorded velocity command must not be replayed without --allow-commands.
        let cmd = msg::VelocityCommand {
            header: None,
            v: 0.3,
            omega: 0.0,
        };
        rec.write(
            &format!("push/{robot}/cmd_vel"),
            &cmd,
            5_000_000_000,
            5_000_000_000,
        )
        .unwrap_or_else(|e| panic!("{e}"));
        rec.finish().unwrap_or_else(|e| panic!("{e}"));
    }
    let ep = endpoint();
    let session = MeshArgs::loopback(robot, "peer", std::slice::from_ref(&ep), &[])
        .open()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let goals: TypedSubscriber<msg::Goal> =
        TypedSubscriber::declare(&session, format!("push/{robot}/goal"))
            .await
            .unwrap_or_else(|e| panic!("{e}"));
    let cmds: TypedSubscriber<msg::VelocityCommand> =
        TypedSubscriber::declare(&session, format!("push/{robot}/cmd_vel"))
            .await
            .unwrap_or_else(|e| panic!("{e}"));
    let mut args = vec!["replay".to_string(), file.display().to_string()];
    args.extend(MeshArgs::loopback(robot, "client", &[], std::slice::from_ref(&ep)).to_flags());
    let _replay = Service::start(&args);
    let mut got = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(20);
    while got.len() < n as usize && Instant::now() < deadline {
        if let Some(g) = goals.recv_timeout(Duration::from_millis(500)).await {
            got.push((g.msg.x as u64, g.received_ns));
        }
    }
    assert_eq!(
        got.iter().map(|g| g.0).collect::<Vec<_>>(),
        (0..n).collect::<Vec<_>>(),
        "every message, in order"
    );
    let mut gaps: Vec<f64> = got
        .windows(2)
        .map(|w| (w[1].1 - w[0].1) as f64 * 1e-6)
        .collect();
    gaps.sort_by(|a, b| a.total_cmp(b));
    let median = gaps[gaps.len() / 2];
    let span = (got[got.len() - 1].1 - got[0].1) as f64 * 1e-6;
    assert!(
        (median - spacing_ms as f64).abs() < 5.0,
        "median spacing {median:.2} ms"
    );
    assert!(
        (span - ((n - 1) * spacing_ms) as f64).abs() < 200.0,
        "span {span:.0} ms"
    );
    assert!(
        cmds.try_recv().is_none(),
        "commands are held back without --allow-commands"
    );
    let _ = session.close().await;
    let _ = std::fs::remove_file(&file);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_logger_loses_at_most_about_one_second() {
    let robot = "crashbot";
    let file = std::env::temp_dir().join(format!("push-crash-{}.mcap", std::process::id()));
    let ep = endpoint();
    let session = MeshArgs::loopback(robot, "peer", std::slice::from_ref(&ep), &[])
        .open()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let mut args = vec![
        "log".to_string(),
        "record".into(),
        "--out".into(),
        file.display().to_string(),
    ];
    args.extend(MeshArgs::loopback(robot, "client", &[], std::slice::from_ref(&ep)).to_flags());
    let mut logger = Service::start(&args);
    assert!(
        wait_for_service(&session, robot, "logger", Duration::from_secs(20)).await,
        "logger up"
    );
    tokio::time::sleep(Duration::from_millis(500)).await;
    let publisher: TypedPublisher<msg::Goal> =
        TypedPublisher::declare(&session, format!("push/{robot}/goal"), Qos::Reliable)
            .await
            .unwrap_or_else(|e| panic!("{e}"));
    let start = Instant::now();
    let mut sent = Vec::new();
    let mut i = 0u64;
    while start.elapsed() < Duration::from_millis(3500) {
        publisher
            .put(&goal(i))
            .await
            .unwrap_or_else(|e| panic!("{e}"));
        sent.push(Instant::now());
        i += 1;
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    let killed = Instant::now();
    logger.kill9();
    let bytes = std::fs::read(&file).unwrap_or_else(|e| panic!("{e}"));
    // What a reader written from the MCAP spec finds: whole records only, no placeholder.
    let spec = push_tests::mcap_spec::read(&bytes);
    assert_eq!((&spec.error, spec.cut_at), (&None, None), "{spec:?}");
    let rec = recover_messages(&bytes);
    let recovered: Vec<u64> = rec
        .messages
        .iter()
        .filter(|m| m.topic.ends_with("/goal"))
        .filter_map(|m| <msg::Goal as prost::Message>::decode(m.data.as_slice()).ok())
        .map(|g| g.x as u64)
        .collect();
    assert_eq!(
        recovered,
        (0..recovered.len() as u64).collect::<Vec<_>>(),
        "a prefix, in order"
    );
    let spec_goals: usize = spec
        .topics
        .iter()
        .filter(|(t, _)| t.ends_with("/goal"))
        .map(|(_, n)| n)
        .sum();
    assert_eq!(
        spec_goals,
        recovered.len(),
        "both readers read the same messages"
    );
    let older = sent
        .iter()
        .filter(|t| killed.duration_since(**t) > Duration::from_millis(1300))
        .count();
    assert!(
        recovered.len() >= older,
        "{} of {} recovered; {older} were sent more than 1.3 s before the kill",
        recovered.len(),
        sent.len()
    );
    let _ = session.close().await;
    let _ = std::fs::remove_file(&file);
}

#[test]
fn the_demo_records_itself_and_its_recording_trains_a_model() {
    let dir = std::env::temp_dir().join(format!("push-demo-rec-{}", std::process::id()));
    let run = |args: &[&str]| {
        let out = std::process::Command::new(push_tests::pushctl())
            .args(args)
            .stderr(std::process::Stdio::null())
            .output()
            .unwrap_or_else(|e| panic!("{e}"));
        assert!(out.status.success(), "pushctl {args:?} failed");
        String::from_utf8_lossy(&out.stdout).to_string()
    };
    let d = dir.display().to_string();
    let model = push_tests::SIM_BOX_MODEL_DIR;
    let stdout = run(&["demo", "--goal", "1.5,0", "--model", model, "--out", &d]);
    let recording = dir.join("recording.mcap");
    assert!(
        stdout.contains(&recording.display().to_string()),
        "the demo prints its recording's path: {stdout}"
    );
    let info: serde_json::Value = serde_json::from_str(&run(&[
        "log",
        "info",
        "--json",
        &recording.display().to_string(),
    ]))
    .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(info["has_summary"], true);
    // The whole episode: its start event and the simulator's states from the first on.
    let rec = push_node::record::read_recording(&recording).unwrap_or_else(|e| panic!("{e}"));
    let first_state = rec
        .messages
        .iter()
        .find(|m| m.topic == "push/husky0/state")
        .and_then(|m| <msg::PushState as prost::Message>::decode(m.data.as_slice()).ok())
        .and_then(|s| s.header)
        .map(|h| h.seq);
    assert_eq!(first_state, Some(0), "the recording starts late");
    let started = rec.messages.iter().any(|m| {
        m.topic == "push/husky0/events"
            && <msg::EpisodeEvent as prost::Message>::decode(m.data.as_slice())
                .is_ok_and(|e| e.kind == msg::EventKind::EpisodeStart as i32)
    });
    assert!(started, "no EPISODE_START in the recording");
    let channels = info["channels"].as_array().cloned().unwrap_or_default();
    for (topic, schema) in [
        ("push/husky0/state", "push.v1.PushState"),
        ("push/husky0/cmd_vel", "push.v1.VelocityCommand"),
        ("push/husky0/mppi/diag", "push.v1.ControllerDiagnostics"),
    ] {
        assert!(
            channels.iter().any(|c| c["topic"] == topic
                && c["schema"] == schema
                && c["messages"].as_u64().unwrap_or(0) > 10),
            "{topic} in {channels:?}"
        );
    }
    let m = dir.join("model").display().to_string();
    run(&[
        "train",
        "--data",
        &recording.display().to_string(),
        "--members",
        "1",
        "--hidden",
        "16,16",
        "--max-epochs",
        "5",
        "--batch-size",
        "16",
        "--out",
        &m,
    ]);
    let card: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join("model/model.json")).unwrap_or_else(|e| panic!("{e}")),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    assert!(
        card["dataset"]["train_transitions"].as_u64().unwrap_or(0) > 20,
        "{}",
        card["dataset"]
    );
    assert!(dir.join("model/weights.safetensors").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_empty_or_foreign_file_is_not_called_a_whole_recording() {
    let dir = std::env::temp_dir().join(format!("push-empty-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
    for (name, bytes, why) in [
        ("empty.mcap", &b""[..], "the file is empty"),
        (
            "text.mcap",
            &b"not a recording"[..],
            "without the MCAP magic",
        ),
    ] {
        let file = dir.join(name);
        std::fs::write(&file, bytes).unwrap_or_else(|e| panic!("{e}"));
        for cmd in [vec!["log", "info"], vec!["log", "recover"]] {
            let mut c = std::process::Command::new(push_tests::pushctl());
            c.args(&cmd).arg(&file);
            if cmd[1] == "recover" {
                c.arg(dir.join("out.mcap"));
            }
            let out = c.output().unwrap_or_else(|e| panic!("{e}"));
            let stderr = String::from_utf8_lossy(&out.stderr);
            assert!(!out.status.success(), "{cmd:?} {name}");
            assert!(stderr.contains(why), "{cmd:?} {name}: {stderr}");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
