//! `pushctl topics`: what is live on the mesh (liveliness tokens) and what flows (key, type, rate).

use anyhow::{Context, Result};
use push_node::{list_alive, MeshArgs};
use push_proto::keys;
use serde::Serialize;
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// Arguments of `pushctl topics`.
#[derive(Debug, clap::Args)]
pub struct TopicsArgs {
    /// How long to listen to measure rates, seconds.
    #[arg(long, default_value_t = 2.0)]
    pub seconds: f64,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// One stream seen on the mesh.
#[derive(Debug, Serialize)]
pub struct StreamStats {
    /// Key expression.
    pub key: String,
    /// Message type from the sample's encoding (empty if the publisher did not say).
    pub message_type: String,
    /// Messages received in the window.
    pub messages: u64,
    /// Messages per second.
    pub rate_hz: f64,
    /// Mean payload size, bytes.
    pub mean_bytes: f64,
}

/// What `pushctl topics` reports.
#[derive(Debug, Serialize)]
pub struct TopicsReport {
    /// Live services as `robot/service`.
    pub services: Vec<String>,
    /// Streams with traffic in the window.
    pub streams: Vec<StreamStats>,
    /// Listening window, seconds.
    pub window_s: f64,
}

/// Lists live services and measures stream rates for `seconds`.
pub async fn observe(session: &push_node::zenoh::Session, seconds: f64) -> Result<TopicsReport> {
    let sub = session
        .declare_subscriber(keys::everything())
        .await
        .map_err(|e| anyhow::anyhow!("subscribing to {}: {e}", keys::everything()))?;
    let alive = list_alive(session, Duration::from_millis(1000)).await?;
    let start = Instant::now();
    let window = Duration::from_secs_f64(seconds.max(0.1));
    let mut counts: BTreeMap<String, (String, u64, u64)> = BTreeMap::new();
    while let Some(remaining) = window.checked_sub(start.elapsed()) {
        let Ok(Ok(sample)) = tokio::time::timeout(remaining, sub.recv_async()).await else {
            break;
        };
        let entry = counts
            .entry(sample.key_expr().as_str().to_string())
            .or_insert_with(|| {
                let schema = push_node::message_type_of(sample.encoding())
                    .unwrap_or_else(|| sample.encoding().to_string());
                (schema, 0, 0)
            });
        entry.1 += 1;
        entry.2 += sample.payload().len() as u64;
    }
    let elapsed = start.elapsed().as_secs_f64();
    let streams = counts
        .into_iter()
        .map(|(key, (message_type, n, bytes))| StreamStats {
            key,
            message_type,
            messages: n,
            rate_hz: n as f64 / elapsed,
            mean_bytes: bytes as f64 / n.max(1) as f64,
        })
        .collect();
    Ok(TopicsReport {
        services: alive
            .iter()
            .map(|a| format!("{}/{}", a.robot, a.service))
            .collect(),
        streams,
        window_s: elapsed,
    })
}

/// `pushctl topics`
pub async fn run(mesh: &MeshArgs, args: &TopicsArgs) -> Result<()> {
    let session = mesh.open().await.context("joining the mesh")?;
    let report = observe(&session, args.seconds).await?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!("services ({}):", report.services.len());
        for s in &report.services {
            println!("  {s}");
        }
        println!("streams over {:.1} s:", report.window_s);
        println!(
            "  {:<32} {:<34} {:>9} {:>8}",
            "key", "type", "rate Hz", "bytes"
        );
        for s in &report.streams {
            println!(
                "  {:<32} {:<34} {:>9.1} {:>8.0}",
                s.key, s.message_type, s.rate_hz, s.mean_bytes
            );
        }
    }
    let _ = session.close().await;
    Ok(())
}
