//! Liveliness: which services are on the mesh.

use crate::error::zerr;
use crate::error::NodeError;
use push_proto::keys;
use std::time::Duration;
use zenoh::Session;

/// A live service seen through its liveliness token.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub struct AliveService {
    /// Robot name.
    pub robot: String,
    /// Service name.
    pub service: String,
}

/// Lists the services whose liveliness tokens are on the mesh.
pub async fn list_alive(
    session: &Session,
    timeout: Duration,
) -> Result<Vec<AliveService>, NodeError> {
    let replies = session
        .liveliness()
        .get(keys::alive_all())
        .timeout(timeout)
        .await
        .map_err(zerr("liveliness get"))?;
    let mut out = Vec::new();
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result() {
            if let Some((robot, service)) = keys::parse_alive(sample.key_expr().as_str()) {
                out.push(AliveService {
                    robot: robot.to_string(),
                    service: service.to_string(),
                });
            }
        }
    }
    out.sort();
    out.dedup();
    Ok(out)
}

/// Waits until `push/<robot>/alive/<service>` is on the mesh; `false` after `timeout`.
pub async fn wait_for_service(
    session: &Session,
    robot: &str,
    service: &str,
    timeout: Duration,
) -> bool {
    let start = std::time::Instant::now();
    while start.elapsed() < timeout {
        if let Ok(alive) = list_alive(session, Duration::from_millis(300)).await {
            if alive
                .iter()
                .any(|a| a.robot == robot && a.service == service)
            {
                return true;
            }
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    false
}

/// Whether a service's liveliness token is on the mesh, kept current by a liveliness subscriber
/// (with history: a token already there counts at once).
pub struct AliveWatch {
    alive: std::sync::Arc<std::sync::atomic::AtomicBool>,
    _subscriber: zenoh::pubsub::Subscriber<()>,
}

impl AliveWatch {
    /// Watches `push/<robot>/alive/<service>` (`robot` may be `*`: any robot's).
    pub async fn declare(session: &Session, robot: &str, service: &str) -> Result<Self, NodeError> {
        let alive = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let flag = alive.clone();
        let subscriber = session
            .liveliness()
            .declare_subscriber(keys::alive(robot, service))
            .history(true)
            .callback(move |s| {
                flag.store(
                    s.kind() == zenoh::sample::SampleKind::Put,
                    std::sync::atomic::Ordering::Relaxed,
                );
            })
            .await
            .map_err(zerr("declare liveliness subscriber"))?;
        Ok(AliveWatch {
            alive,
            _subscriber: subscriber,
        })
    }

    /// The token is on the mesh now.
    pub fn alive(&self) -> bool {
        self.alive.load(std::sync::atomic::Ordering::Relaxed)
    }
}
