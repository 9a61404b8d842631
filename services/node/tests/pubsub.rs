//! The typed subscriber on a real loopback mesh: bad payloads are logged and dropped, and it keeps
//! going.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use push_node::{free_loopback_endpoint, MeshArgs, Qos, TypedPublisher, TypedSubscriber};
use push_proto::msg::*;
use std::time::Duration;

fn header() -> Option<Header> {
    Some(Header {
        stamp_ns: 1_700_000_000_000_000_123,
        seq: 42,
        frame_id: "world".into(),
    })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn subscriber_drops_bad_payloads_and_keeps_going() {
    let ep = match free_loopback_endpoint() {
        Ok(e) => e,
        Err(e) => panic!("{e}"),
    };
    let a = MeshArgs::loopback("t", "peer", std::slice::from_ref(&ep), &[])
        .open()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let b = MeshArgs::loopback("t", "client", &[], &[ep])
        .open_with_retry(Duration::from_secs(5))
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let key = push_proto::keys::stream("t", push_proto::keys::Stream::CmdVel);
    let sub: TypedSubscriber<VelocityCommand> = TypedSubscriber::declare(&b, key.clone())
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let publisher: TypedPublisher<VelocityCommand> =
        TypedPublisher::declare(&a, key.clone(), Qos::Reliable)
            .await
            .unwrap_or_else(|e| panic!("{e}"));
    tokio::time::sleep(Duration::from_millis(300)).await;
    // Raw garbage, then a message that decodes but is invalid, then a good one.
    a.put(key.clone(), vec![0xffu8, 0xff, 0xff])
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let nan = VelocityCommand {
        header: header(),
        v: f64::NAN,
        omega: 0.0,
    };
    publisher.put(&nan).await.unwrap_or_else(|e| panic!("{e}"));
    let good = VelocityCommand {
        header: header(),
        v: 0.25,
        omega: 0.0,
    };
    publisher.put(&good).await.unwrap_or_else(|e| panic!("{e}"));
    let got = sub
        .recv_timeout(Duration::from_secs(5))
        .await
        .map(|r| r.msg);
    assert_eq!(got, Some(good));
    assert_eq!(sub.dropped(), 2);
    let _ = a.close().await;
    let _ = b.close().await;
}

/// Every message names its sender: the publishing session's Zenoh id.
/// A service's liveliness is counted per session: of two model servers, one going away leaves
/// the service alive; the second going away ends it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn messages_name_their_session_and_liveliness_counts_sessions() {
    use push_node::{AliveWatch, Node};
    let ep = free_loopback_endpoint().unwrap_or_else(|e| panic!("{e}"));
    let hub = MeshArgs::loopback("t2", "router", std::slice::from_ref(&ep), &[])
        .open()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let join = MeshArgs::loopback("t2", "client", &[], std::slice::from_ref(&ep));
    let watch = AliveWatch::declare(&hub, "*", "model-server")
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let key = push_proto::keys::stream("t2", push_proto::keys::Stream::CmdVel);
    let sub: TypedSubscriber<VelocityCommand> = TypedSubscriber::declare(&hub, key.clone())
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let a = Node::start(&join, "model-server")
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let b = Node::start(&join, "model-server")
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    let publisher: TypedPublisher<VelocityCommand> =
        TypedPublisher::declare(a.session(), key, Qos::Reliable)
            .await
            .unwrap_or_else(|e| panic!("{e}"));
    let wait_until = |f: &dyn Fn() -> bool| {
        let start = std::time::Instant::now();
        while !f() && start.elapsed() < Duration::from_secs(5) {
            std::thread::sleep(Duration::from_millis(20));
        }
        f()
    };
    assert!(
        wait_until(&|| watch.sessions().len() == 2),
        "{:?}",
        watch.sessions()
    );
    tokio::time::sleep(Duration::from_millis(200)).await;
    let msg = VelocityCommand {
        header: header(),
        v: 0.1,
        omega: 0.0,
    };
    publisher.put(&msg).await.unwrap_or_else(|e| panic!("{e}"));
    let got = sub
        .recv_timeout(Duration::from_secs(5))
        .await
        .unwrap_or_else(|| panic!("no message"));
    assert_eq!(got.source, Some(a.session().zid().to_string()));
    drop(publisher);
    a.close().await.unwrap_or_else(|e| panic!("{e}"));
    assert!(wait_until(&|| watch.sessions().len() == 1));
    assert!(watch.alive(), "the other server is still there");
    b.close().await.unwrap_or_else(|e| panic!("{e}"));
    assert!(wait_until(&|| !watch.alive()));
}
