//! The live view over a real mesh: the simulator and the MPPI controller run as processes, the
//! view serves the Foxglove WebSocket protocol, and a client of our own (the protocol spoken by
//! hand: `foxglove.sdk.v1`, JSON control messages, binary message data) connects, reads the
//! advertised channels with their schemas, subscribes and decodes the scene messages with those
//! schemas (dynamically, from the advertised FileDescriptorSet, not with compiled-in types).
//!
//! Bad clients then try to break it: garbage frames, subscriptions to channels that do not exist,
//! and a client that subscribes to everything and reads nothing. A well-behaved client keeps
//! receiving the scene at its rate, and the view's memory stays bounded.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use base64::Engine as _;
use futures_util::{SinkExt, StreamExt};
use prost_reflect::{DescriptorPool, DynamicMessage, MessageDescriptor, ReflectMessage, Value};
use push_node::wait_for_service;
use push_tests::{client, endpoint, listen_flags, Service};
use std::collections::HashMap;
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::http::HeaderValue;
use tokio_tungstenite::tungstenite::Message;

type Ws =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

fn connect_flags(robot: &str, ep: &str) -> Vec<String> {
    push_node::MeshArgs::loopback(robot, "client", &[], &[ep.to_string()]).to_flags()
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

async fn connect(port: u16) -> Ws {
    let start = Instant::now();
    loop {
        let mut req = format!("ws://127.0.0.1:{port}")
            .into_client_request()
            .unwrap();
        req.headers_mut().insert(
            "sec-websocket-protocol",
            HeaderValue::from_static("foxglove.sdk.v1"),
        );
        match tokio_tungstenite::connect_async(req).await {
            Ok((ws, response)) => {
                assert_eq!(
                    response.headers().get("sec-websocket-protocol").unwrap(),
                    "foxglove.sdk.v1"
                );
                return ws;
            }
            Err(e) if start.elapsed() < Duration::from_secs(20) => {
                let _ = e;
                tokio::time::sleep(Duration::from_millis(200)).await;
            }
            Err(e) => panic!("connecting to the view on port {port}: {e}"),
        }
    }
}

/// A channel as the server advertised it, with its schema decoded.
struct Channel {
    topic: String,
    descriptor: MessageDescriptor,
}

/// Reads the channels the server advertises until every topic of `wanted` is among them (or 30 s
/// pass): id → channel.
async fn advertised(ws: &mut Ws, wanted: &[String]) -> HashMap<u64, Channel> {
    let mut channels = HashMap::new();
    let mut server_info = false;
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(30) {
        let have = |c: &HashMap<u64, Channel>| {
            wanted
                .iter()
                .all(|t| c.values().any(|ch: &Channel| &ch.topic == t))
        };
        if have(&channels) {
            break;
        }
        let Ok(Some(Ok(m))) = tokio::time::timeout(Duration::from_secs(1), ws.next()).await else {
            continue;
        };
        let Message::Text(text) = m else { continue };
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        match v["op"].as_str() {
            Some("serverInfo") => server_info = true,
            Some("advertise") => {
                for c in v["channels"].as_array().unwrap() {
                    assert_eq!(c["encoding"], "protobuf", "{c}");
                    let schema = base64::engine::general_purpose::STANDARD
                        .decode(c["schema"].as_str().unwrap())
                        .unwrap();
                    let pool = DescriptorPool::decode(schema.as_slice())
                        .unwrap_or_else(|e| panic!("schema of {}: {e}", c["topic"]));
                    let name = c["schemaName"].as_str().unwrap();
                    let descriptor = pool
                        .get_message_by_name(name)
                        .unwrap_or_else(|| panic!("{name} is not in its own schema"));
                    channels.insert(
                        c["id"].as_u64().unwrap(),
                        Channel {
                            topic: c["topic"].as_str().unwrap().to_string(),
                            descriptor,
                        },
                    );
                }
            }
            _ => {}
        }
    }
    assert!(server_info, "no serverInfo message");
    let topics: Vec<&str> = channels.values().map(|c| c.topic.as_str()).collect();
    for t in wanted {
        assert!(
            topics.contains(&t.as_str()),
            "{t} not advertised; have {topics:?}"
        );
    }
    channels
}

/// Subscribes to the channels of `topics` under subscription ids 1, 2, ...: id → topic.
async fn subscribe(
    ws: &mut Ws,
    channels: &HashMap<u64, Channel>,
    topics: &[String],
) -> HashMap<u32, u64> {
    let mut subs = HashMap::new();
    let mut list = Vec::new();
    for (i, t) in topics.iter().enumerate() {
        let (&id, _) = channels.iter().find(|(_, c)| &c.topic == t).unwrap();
        subs.insert(i as u32 + 1, id);
        list.push(serde_json::json!({"id": i + 1, "channelId": id}));
    }
    let msg = serde_json::json!({"op": "subscribe", "subscriptions": list});
    ws.send(Message::text(msg.to_string())).await.unwrap();
    subs
}

/// Binary message data: opcode 1, subscription id (u32 LE), log time (u64 LE), payload.
fn message_data(bytes: &[u8]) -> Option<(u32, u64, &[u8])> {
    if bytes.len() < 13 || bytes[0] != 1 {
        return None;
    }
    let sub = u32::from_le_bytes(bytes[1..5].try_into().ok()?);
    let time = u64::from_le_bytes(bytes[5..13].try_into().ok()?);
    Some((sub, time, &bytes[13..]))
}

/// Receives for `window` and decodes each message with its channel's advertised schema:
/// topic → the decoded messages.
async fn receive(
    ws: &mut Ws,
    channels: &HashMap<u64, Channel>,
    subs: &HashMap<u32, u64>,
    window: Duration,
) -> HashMap<String, Vec<DynamicMessage>> {
    let mut got: HashMap<String, Vec<DynamicMessage>> = HashMap::new();
    let end = Instant::now() + window;
    while Instant::now() < end {
        let left = end.saturating_duration_since(Instant::now());
        let Ok(Some(Ok(m))) = tokio::time::timeout(left, ws.next()).await else {
            continue;
        };
        let Message::Binary(bytes) = m else { continue };
        let Some((sub, _, payload)) = message_data(&bytes) else {
            continue;
        };
        let channel = &channels[&subs[&sub]];
        let decoded = DynamicMessage::decode(channel.descriptor.clone(), payload)
            .unwrap_or_else(|e| panic!("{} does not decode with its schema: {e}", channel.topic));
        got.entry(channel.topic.clone()).or_default().push(decoded);
    }
    got
}

fn field<'a>(m: &'a DynamicMessage, name: &str) -> std::borrow::Cow<'a, Value> {
    m.get_field_by_name(name)
        .unwrap_or_else(|| panic!("no field {name} in {}", m.descriptor().full_name()))
}

fn list_len(m: &DynamicMessage, name: &str) -> usize {
    field(m, name).as_list().map_or(0, |l| l.len())
}

fn first_entity(update: &DynamicMessage) -> DynamicMessage {
    field(update, "entities").as_list().unwrap()[0]
        .as_message()
        .unwrap()
        .clone()
}

fn rss_kib(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_view_serves_the_live_scene_and_keeps_serving_through_bad_clients() {
    let robot = "viewbot";
    let model = push_tests::SIM_BOX_MODEL_DIR.to_string();
    let ep = endpoint();
    let mut sim_args = vec!["sim".to_string(), "--clock".into(), "realtime".into()];
    sim_args.extend(listen_flags(robot, &ep));
    let _sim = Service::start(&sim_args);
    let session = client(robot, &ep).await;
    let port = free_port();
    let mut view_args = vec![
        "view".to_string(),
        "--ws-listen".into(),
        format!("127.0.0.1:{port}"),
    ];
    view_args.extend(connect_flags(robot, &ep));
    let view = Service::start(&view_args);
    assert!(wait_for_service(&session, robot, "view", Duration::from_secs(20)).await);
    // A light controller: what is tested is the view, not MPPI's speed on a shared CI machine.
    let mut mppi_args = vec![
        "mppi".to_string(),
        "--goal".into(),
        "3,0".into(),
        "--model".into(),
        model,
        "--samples".into(),
        "128".into(),
        "--horizon".into(),
        "20".into(),
    ];
    mppi_args.extend(connect_flags(robot, &ep));
    let _mppi = Service::start(&mppi_args);
    assert!(wait_for_service(&session, robot, "mppi", Duration::from_secs(20)).await);

    let topics: Vec<String> = [
        format!("/{robot}/scene/robot"),
        format!("/{robot}/scene/mppi"),
        format!("/{robot}/scene/world"),
        format!("/{robot}/tf"),
        format!("/{robot}/scan"),
        format!("push/{robot}/cmd_vel"),
        format!("push/{robot}/state"),
        format!("/{robot}/velocity"),
        format!("/{robot}/scene/goal"),
    ]
    .into();
    let mut good = connect(port).await;
    let channels = advertised(&mut good, &topics).await;
    let subs = subscribe(&mut good, &channels, &topics).await;
    let got = receive(&mut good, &channels, &subs, Duration::from_secs(3)).await;

    // The robot and the box: two cubes where the state says they are.
    let robot_scene = &got[&topics[0]];
    assert!(
        robot_scene.len() >= 30,
        "{} robot updates in 3 s",
        robot_scene.len()
    );
    let entity = first_entity(robot_scene.last().unwrap());
    assert_eq!(field(&entity, "frame_id").as_str(), Some("world"));
    assert_eq!(list_len(&entity, "cubes"), 2);
    assert_eq!(list_len(&entity, "lines"), 1, "the bumper arc");
    // MPPI: the shown samples and the chosen paths of robot and box.
    let mppi = &got[&topics[1]];
    assert!(!mppi.is_empty(), "no MPPI scene");
    let lines = list_len(&first_entity(mppi.last().unwrap()), "lines");
    assert!(
        lines >= 3,
        "{lines} lines: expected samples plus the chosen robot and box paths"
    );
    assert!(
        got[&topics[2]].len() >= 2,
        "the world scene is re-sent every second"
    );
    let tf = got[&topics[3]].last().unwrap();
    assert_eq!(list_len(tf, "transforms"), 2);
    let scan = got[&topics[4]].last().unwrap();
    assert!(list_len(scan, "ranges") > 100);
    // The pass-through streams decode with our own schema and are plottable numbers.
    let cmd = got[&topics[5]].last().unwrap();
    assert_eq!(cmd.descriptor().full_name(), "push.v1.VelocityCommand");
    assert!(field(cmd, "v").as_f64().unwrap().is_finite());
    let state = got[&topics[6]].last().unwrap();
    let measured = field(state, "robot").as_message().unwrap().clone();
    assert!(field(&measured, "v").as_f64().unwrap().is_finite());
    // The measured velocity as its own plottable topic, at the scene rate.
    let velocity = &got[&topics[7]];
    assert!(
        velocity.len() >= 30,
        "{} measured velocities in 3 s",
        velocity.len()
    );
    // The goal came from the controller's flag, through its diagnostics: a disc at (3, 0).
    let goal = first_entity(got[&topics[8]].last().unwrap());
    let disc = field(&goal, "cylinders").as_list().unwrap()[0]
        .as_message()
        .unwrap()
        .clone();
    let pose = field(&disc, "pose").as_message().unwrap().clone();
    let position = field(&pose, "position").as_message().unwrap().clone();
    assert_eq!(field(&position, "x").as_f64(), Some(3.0));

    // Bad clients.
    let mut garbage = connect(port).await;
    garbage
        .send(Message::binary(vec![0xff, 0, 1, 2, 3]))
        .await
        .unwrap();
    garbage.send(Message::text("{ not json")).await.unwrap();
    garbage
        .send(Message::text(
            r#"{"op":"subscribe","subscriptions":[{"id":7,"channelId":999999}]}"#,
        ))
        .await
        .unwrap();
    garbage
        .send(Message::text(
            r#"{"op":"unsubscribe","subscriptionIds":[4242]}"#,
        ))
        .await
        .unwrap();
    let mut deaf = connect(port).await;
    let deaf_channels = advertised(&mut deaf, &topics).await;
    let all: Vec<String> = deaf_channels.values().map(|c| c.topic.clone()).collect();
    subscribe(&mut deaf, &deaf_channels, &all).await;
    // From here the deaf client reads nothing while the scene streams to it.
    let pid = view.child.id();
    let rss_before = rss_kib(pid);
    // The good client keeps its rate while the others misbehave.
    let got = receive(&mut good, &channels, &subs, Duration::from_secs(6)).await;
    let robot_updates = got.get(&topics[0]).map_or(0, Vec::len);
    assert!(
        robot_updates >= 60,
        "{robot_updates} robot updates in 6 s with a deaf client connected"
    );
    let rss_after = rss_kib(pid);
    assert!(
        rss_after < rss_before + 64 * 1024,
        "the view grew from {rss_before} KiB to {rss_after} KiB while a client read nothing"
    );
    // The view is still there and still accepts clients.
    let mut late = connect(port).await;
    advertised(&mut late, &topics[..1]).await;
    drop((garbage, deaf, late));
    drop(good);
}
