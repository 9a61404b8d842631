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

/// Waits until a `push/<robot>/alive/<service>/<zid>` token is on the mesh; `false` after
/// `timeout`.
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

/// Which sessions run a service, kept current by a liveliness subscriber (with history: tokens
/// already there count at once). Each session's token is told apart by its Zenoh id, so that one
/// of two servers going away does not count as both.
pub struct AliveWatch {
    sessions: std::sync::Arc<std::sync::Mutex<std::collections::BTreeSet<String>>>,
    _subscriber: zenoh::pubsub::Subscriber<()>,
}

impl AliveWatch {
    /// Watches `push/<robot>/alive/<service>/*` (`robot` may be `*`: any robot's).
    pub async fn declare(session: &Session, robot: &str, service: &str) -> Result<Self, NodeError> {
        let sessions =
            std::sync::Arc::new(std::sync::Mutex::new(std::collections::BTreeSet::new()));
        let set = sessions.clone();
        let subscriber = session
            .liveliness()
            .declare_subscriber(keys::alive(robot, service))
            .history(true)
            .callback(move |s| {
                let key = s.key_expr().as_str().to_string();
                let Some((robot, _, Some(zid))) = keys::parse_alive_token(&key) else {
                    return;
                };
                // Robot and session together: with `*` two robots' servers are two entries.
                let id = format!("{robot}/{zid}");
                let mut set = set.lock().unwrap_or_else(|p| p.into_inner());
                if s.kind() == zenoh::sample::SampleKind::Put {
                    set.insert(id);
                } else {
                    set.remove(&id);
                }
            })
            .await
            .map_err(zerr("declare liveliness subscriber"))?;
        Ok(AliveWatch {
            sessions,
            _subscriber: subscriber,
        })
    }

    /// Some session runs the service now.
    pub fn alive(&self) -> bool {
        let set = self.sessions.lock().unwrap_or_else(|p| p.into_inner());
        !set.is_empty()
    }

    /// The sessions (`<robot>/<zid>`) that run it now.
    pub fn sessions(&self) -> Vec<String> {
        let set = self.sessions.lock().unwrap_or_else(|p| p.into_inner());
        set.iter().cloned().collect()
    }
}
