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
