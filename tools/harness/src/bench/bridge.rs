//! `pushctl bench bridge`: the Husky bridge on loopback (rmw_zenoh, Jazzy). Command latency from
//! our `cmd_vel` to the CDR publication (inside the bridge, and end to end to a ROS-side
//! subscriber); time from the last command to the watchdog's zero; time from `kill -9` of the
//! controller process (`pushctl bridge drive`) to the zero on the ROS side.

use anyhow::{Context, Result};
use push_husky_bridge::ros::{self, TwistStamped};
use push_husky_bridge::BridgeConfig;
use push_models::stats::percentile;
use push_node::{free_loopback_endpoint, now_ns, MeshArgs, Node, Qos, Sequencer, TypedPublisher};
use push_proto::keys::{self, Stream};
use push_proto::msg;
use serde::Serialize;
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

#[derive(Debug, Serialize)]
struct BridgeBench {
    /// Receipt of our cmd_vel in the bridge to the CDR publication returning, µs.
    cmd_latency_us_p50: f64,
    cmd_latency_us_p99: f64,
    /// Controller's put to the ROS-side subscriber's receipt, µs (two Zenoh hops on loopback).
    cmd_e2e_latency_us_p50: f64,
    cmd_e2e_latency_us_p99: f64,
    /// Commands paired with their frame for the end-to-end figure.
    e2e_frames: usize,
    commands: usize,
    /// Last command to the watchdog's zero (timeout 0.25 s), ms, per trial.
    timeout_to_zero_ms: Vec<f64>,
    /// kill -9 of the controller process to the zero on the ROS side, ms, per trial.
    kill_to_zero_ms: Vec<f64>,
    kill_to_zero_ms_max: f64,
}

type Frames = Arc<Mutex<Vec<(Instant, f64)>>>;

async fn first_zero_after(frames: &Frames, t: Instant, within: Duration) -> Option<Duration> {
    let start = Instant::now();
    while start.elapsed() < within {
        if let Some(z) = frames.lock().ok().and_then(|f| {
            f.iter()
                .find(|(at, v)| *at > t && *v == 0.0)
                .map(|(at, _)| at.duration_since(t))
        }) {
            return Some(z);
        }
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    None
}

/// Runs the benchmark and writes `out/bench.json`.
pub async fn run(base: &MeshArgs, commands: usize, kills: usize, out: &Path) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let robot = base.robot.clone();
    let ep = free_loopback_endpoint()?;
    let mut mesh = MeshArgs::loopback(&robot, "peer", std::slice::from_ref(&ep), &[]);
    mesh.zenoh_config = base.zenoh_config.clone();
    let node = Node::start(&mesh, "bridge").await?;
    // Acceleration bounds out of the way so every frame carries its command's value exactly (the
    // frames pair with the commands by value); the velocity bounds stay.
    let mut cfg = BridgeConfig::default();
    cfg.limits.accel = 1e6;
    cfg.limits.yaw_accel = 1e6;
    let cmd_key = cfg
        .naming()
        .topic_key(&cfg.topics.cmd_vel, "geometry_msgs/msg/TwistStamped")?;
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let bridge = tokio::spawn(async move {
        let r = push_husky_bridge::run(&node, cfg, false, async {
            let _ = stop_rx.await;
        })
        .await;
        let _ = node.close().await;
        r
    });
    let mut peer_mesh = MeshArgs::loopback(&robot, "client", &[], std::slice::from_ref(&ep));
    peer_mesh.zenoh_config = base.zenoh_config.clone();
    let peer = peer_mesh.open_with_retry(Duration::from_secs(10)).await?;
    let frames: Frames = Arc::default();
    let sink = frames.clone();
    let _sub = peer
        .declare_subscriber(cmd_key)
        .callback(move |s| {
            let at = Instant::now();
            if let (Ok(t), Ok(mut f)) = (
                ros::from_cdr::<TwistStamped>(&s.payload().to_bytes()),
                sink.lock(),
            ) {
                f.push((at, t.twist.linear.x));
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("subscribe: {e}"))?;
    let cmds: TypedPublisher<msg::VelocityCommand> =
        TypedPublisher::declare(&peer, keys::stream(&robot, Stream::CmdVel), Qos::Control).await?;
    let token = peer
        .liveliness()
        .declare_token(keys::alive_token(&robot, "mppi", &peer.zid().to_string()))
        .await
        .map_err(|e| anyhow::anyhow!("token: {e}"))?;
    tokio::time::sleep(Duration::from_millis(500)).await;

    // Latency: commands at 50 Hz, faster than the bridge's 20 Hz repeat, so every frame answers one
    // command; a warm-up second first.
    let bar = crate::progress::bar(commands as u64, "bridge commands");
    let mut seq = Sequencer::default();
    let mut put_at = Vec::with_capacity(commands);
    let mut ticker = tokio::time::interval(Duration::from_millis(20));
    let warmup = 50;
    let mut timeout_to_zero_ms = Vec::new();
    let mut e2e: Vec<f64> = Vec::new();
    for round in 0..3 {
        if let Ok(mut f) = frames.lock() {
            f.clear();
        }
        put_at.clear();
        let n = if round == 0 { commands + warmup } else { 20 };
        for i in 0..n {
            ticker.tick().await;
            let v = 0.05 + 0.0001 * (i % 2000) as f64;
            put_at.push(Instant::now());
            cmds.put(&msg::VelocityCommand {
                header: Some(seq.header(now_ns(), "robot")),
                v,
                omega: 0.0,
            })
            .await?;
            if round == 0 {
                bar.inc(1);
            }
        }
        let last = *put_at.last().unwrap_or(&Instant::now());
        let z = first_zero_after(&frames, last, Duration::from_secs(2))
            .await
            .context("no zero after the commands stopped")?;
        timeout_to_zero_ms.push(z.as_secs_f64() * 1e3);
        if round == 0 {
            bar.finish_and_clear();
            // Each command's frame is the first one carrying its (unique) value.
            let got = frames.lock().map(|f| f.clone()).unwrap_or_default();
            let mut from = 0;
            for (i, p) in put_at.iter().enumerate() {
                let v = 0.05 + 0.0001 * (i % 2000) as f64;
                if let Some(k) = got[from..].iter().position(|(_, fv)| *fv == v) {
                    if i >= warmup {
                        e2e.push(got[from + k].0.duration_since(*p).as_secs_f64() * 1e6);
                    }
                    from += k + 1;
                }
            }
        }
        tokio::time::sleep(Duration::from_millis(700)).await;
    }
    drop(token);
    tokio::time::sleep(Duration::from_millis(300)).await;

    // kill -9 of a real controller process.
    let exe = std::env::current_exe().context("pushctl path")?;
    let mut kill_to_zero_ms = Vec::new();
    for _ in 0..kills {
        if let Ok(mut f) = frames.lock() {
            f.clear();
        }
        let mut flags: Vec<String> = ["bridge", "drive", "--v", "0.1", "--as", "mppi"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        flags.extend(
            MeshArgs::loopback(&robot, "client", &[], std::slice::from_ref(&ep)).to_flags(),
        );
        let mut child = std::process::Command::new(&exe)
            .args(&flags)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .context("starting the controller")?;
        let start = Instant::now();
        while start.elapsed() < Duration::from_secs(15)
            && frames
                .lock()
                .map_or(0, |f| f.iter().filter(|(_, v)| *v > 0.0).count())
                < 10
        {
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        // Kill between two commands, at a random-ish phase of the 10 Hz cycle.
        tokio::time::sleep(Duration::from_millis(
            37 * (kill_to_zero_ms.len() as u64 % 3),
        ))
        .await;
        let killed = Instant::now();
        child.kill().context("kill -9")?;
        let _ = child.wait();
        let z = first_zero_after(&frames, killed, Duration::from_secs(2))
            .await
            .context("no zero after kill -9")?;
        kill_to_zero_ms.push(z.as_secs_f64() * 1e3);
        tokio::time::sleep(Duration::from_millis(700)).await;
    }
    let _ = stop_tx.send(());
    let stats = bridge.await.context("bridge task")??;
    let _ = peer.close().await;
    let e2e_frames = e2e.len();
    let result = BridgeBench {
        cmd_latency_us_p50: stats.cmd_latency_us_p50,
        cmd_latency_us_p99: stats.cmd_latency_us_p99,
        cmd_e2e_latency_us_p50: percentile(&mut e2e, 0.5).unwrap_or(0.0),
        cmd_e2e_latency_us_p99: percentile(&mut e2e, 0.99).unwrap_or(0.0),
        e2e_frames,
        commands,
        timeout_to_zero_ms,
        kill_to_zero_ms_max: kill_to_zero_ms.iter().copied().fold(0.0, f64::max),
        kill_to_zero_ms,
    };
    let text = serde_json::to_string_pretty(&result)?;
    std::fs::write(out.join("bench.json"), &text)?;
    println!("{text}");
    Ok(())
}
