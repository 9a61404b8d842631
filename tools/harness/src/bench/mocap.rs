//! `pushctl bench mocap`: the UKF's accuracy on synthetic truth (figure-eight up to 1 m/s, 120 Hz,
//! σ 0.5 mm / 0.2°, a 0.3 s dropout; 10 Monte-Carlo seeds) for each process model, and the live
//! pipeline: a NatNet test server on loopback streams 10 bodies at 120 Hz to the mocap service,
//! which parses, filters and publishes on Zenoh to a subscriber in another session.

use crate::mocap_truth::{self as synth, Accuracy, NeesConsistency, TruthConfig};
use crate::natnet_server::TestServer;
use crate::plot::{color_name, line_plot, Labels, Series, BLUE, GREEN, RED};
use anyhow::{Context, Result};
use push_mocap::natnet::{
    Description, FrameOfData, ModelDef, RigidBody, RigidBodyDescription, Version,
};
use push_mocap::tracker::FilterConfig;
use push_mocap::ukf::ProcessModel;
use push_mocap::MocapConfig;
use push_node::{free_loopback_endpoint, CallbackSubscriber, MeshArgs, Node, Received};
use push_proto::keys::Stream;
use push_proto::msg;
use serde::Serialize;
use std::net::{Ipv4Addr, SocketAddr};
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

#[derive(Debug, Serialize)]
struct ModelCase {
    process: ProcessModel,
    nonholonomic: bool,
    truth: &'static str,
    velocity_rmse_mm_s: f64,
    yaw_rate_rmse_rad_s: f64,
    position_rmse_mm: f64,
    lag_frames: f64,
    dropout_max_velocity_error_mm_s: f64,
    nees: NeesConsistency,
}

#[derive(Debug, Serialize)]
struct MocapBench {
    /// The service's robot filter on the robot truth (the figures).
    velocity_rmse_mm_s: f64,
    yaw_rate_rmse_rad_s: f64,
    lag_frames: f64,
    ms_per_frame_p99: f64,
    frames_lost: u64,
    position_rmse_mm: f64,
    nees: NeesConsistency,
    ms_per_frame_p50: f64,
    frames_sent: u64,
    frames_received: u64,
    bodies: usize,
    rate_hz: f64,
    parse_errors: u64,
    models: Vec<ModelCase>,
}

fn mean(acc: &[Accuracy], f: impl Fn(&Accuracy) -> f64) -> f64 {
    acc.iter().map(f).sum::<f64>() / acc.len().max(1) as f64
}

fn case(filter: &FilterConfig, truth: &TruthConfig, name: &'static str, runs: usize) -> ModelCase {
    let (acc, nees) = synth::monte_carlo(filter, truth, runs, 1.0);
    ModelCase {
        process: filter.process,
        nonholonomic: filter.lateral_speed_sigma.is_some(),
        truth: name,
        velocity_rmse_mm_s: mean(&acc, |a| a.velocity_rmse_mm_s),
        yaw_rate_rmse_rad_s: mean(&acc, |a| a.yaw_rate_rmse_rad_s),
        position_rmse_mm: mean(&acc, |a| a.position_rmse_mm),
        lag_frames: mean(&acc, |a| a.lag_frames),
        dropout_max_velocity_error_mm_s: mean(&acc, |a| a.dropout_max_velocity_error_mm_s),
        nees,
    }
}

/// Velocity-error trace of seed 0 for the plot: RMS over windows of 0.1 s (12 frames).
fn error_trace(filter: &FilterConfig, truth: &TruthConfig) -> Vec<(f64, f64)> {
    let frames = synth::generate(truth, 0);
    let est = synth::run_filter(filter, &frames);
    let sq: Vec<(f64, f64)> = frames
        .iter()
        .zip(&est)
        .filter_map(|(f, e)| {
            e.as_ref().map(|e| {
                (
                    f.t,
                    (e.x[3] - f.truth[3]).powi(2) + (e.x[4] - f.truth[4]).powi(2),
                )
            })
        })
        .filter(|(t, _)| *t >= 1.0)
        .collect();
    sq.chunks(12)
        .map(|c| {
            (
                c[c.len() / 2].0,
                1e3 * (c.iter().map(|p| p.1).sum::<f64>() / c.len() as f64).sqrt(),
            )
        })
        .collect()
}

fn frame_of(i: u64, bodies: usize, rate: f64) -> FrameOfData {
    let t = i as f64 / rate;
    let truth = TruthConfig::default();
    let rigid_bodies = (0..bodies)
        .map(|b| {
            let s = synth::figure_eight(&truth, t + b as f64);
            // Mocap y-up: world (x, y) is mocap (x, −z); heading about mocap +y.
            let (h, w) = (0.5 * s[2]).sin_cos();
            RigidBody {
                id: b as i32 + 1,
                position: [s[0] as f32, 0.2, -s[1] as f32],
                orientation: [0.0, h as f32, 0.0, w as f32],
                mean_error: 0.0003,
                params: 1,
            }
        })
        .collect();
    FrameOfData {
        frame_number: i as i32,
        rigid_bodies,
        timestamp: t + 1.0,
        stamp_camera_mid_exposure: 1_000_000 + i * 83_333,
        stamp_data_received: 1_010_000 + i * 83_333,
        stamp_transmit: 1_020_000 + i * 83_333,
        ..FrameOfData::default()
    }
}

async fn live(
    base: &MeshArgs,
    bodies: usize,
    rate: f64,
    seconds: f64,
) -> Result<(push_mocap::ServiceStats, u64, u64)> {
    let names = ["husky", "box"];
    let model = ModelDef {
        descriptions: (0..bodies)
            .map(|b| {
                Description::RigidBody(RigidBodyDescription {
                    name: names
                        .get(b)
                        .map_or(format!("body{}", b + 1), |n| n.to_string()),
                    id: b as i32 + 1,
                    parent_id: -1,
                    ..RigidBodyDescription::default()
                })
            })
            .collect(),
    };
    let data_port = std::net::UdpSocket::bind("127.0.0.1:0")?
        .local_addr()?
        .port();
    let server = TestServer::start(
        SocketAddr::from((Ipv4Addr::LOCALHOST, 0)),
        Version::V4_1,
        model,
        data_port,
    )
    .await?;
    let mut cfg = MocapConfig::default();
    cfg.natnet.server = Ipv4Addr::LOCALHOST;
    cfg.natnet.local = Ipv4Addr::LOCALHOST;
    cfg.natnet.multicast = false;
    cfg.natnet.data_port = data_port;
    cfg.natnet.command_port = server.command_addr()?.port();
    let endpoint = free_loopback_endpoint()?;
    let mut mesh = MeshArgs::loopback(&base.robot, "peer", std::slice::from_ref(&endpoint), &[]);
    mesh.zenoh_config = base.zenoh_config.clone();
    let node = Node::start(&mesh, "mocap").await?;
    let mut sub_mesh =
        MeshArgs::loopback(&base.robot, "client", &[], std::slice::from_ref(&endpoint));
    sub_mesh.zenoh_config = base.zenoh_config.clone();
    let sub_session = sub_mesh.open_with_retry(Duration::from_secs(5)).await?;
    let received = Arc::new(AtomicU64::new(0));
    let counter = received.clone();
    let _sub = CallbackSubscriber::declare(
        &sub_session,
        push_proto::keys::stream(&base.robot, Stream::MocapBodies),
        move |_: Received<msg::MocapFrame>| {
            counter.fetch_add(1, Ordering::Relaxed);
        },
    )
    .await?;
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let service = {
        let cfg = cfg.clone();
        async move {
            push_mocap::run(
                &node,
                cfg,
                push_mocap::Source::NatNet,
                push_mocap::Outputs::default(),
                async {
                    let _ = stop_rx.await;
                },
            )
            .await
            .map(|s| (s, node))
        }
    };
    let streamer = async {
        let t0 = std::time::Instant::now();
        while server.clients() == 0 && t0.elapsed() < Duration::from_secs(5) {
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        // Let the subscriber's declaration reach the service before counting.
        tokio::time::sleep(Duration::from_millis(500)).await;
        let total = (rate * seconds) as u64;
        let bar = crate::progress::bar(total, "mocap frames");
        let mut ticker = tokio::time::interval(Duration::from_secs_f64(1.0 / rate));
        let mut sent = 0;
        for i in 0..total {
            ticker.tick().await;
            sent += server.send_frame(&frame_of(i, bodies, rate)).await as u64;
            bar.inc(1);
        }
        bar.finish_and_clear();
        tokio::time::sleep(Duration::from_millis(500)).await;
        let _ = stop_tx.send(());
        sent
    };
    let (result, sent) = tokio::join!(service, streamer);
    let (stats, node) = result?;
    node.close().await?;
    let _ = sub_session.close().await;
    Ok((stats, sent, received.load(Ordering::Relaxed)))
}

/// Runs the benchmark and writes `out/bench.json`, `out/velocity_error.png` and `out/plot.md`.
pub async fn run(
    mesh: &MeshArgs,
    runs: usize,
    bodies: usize,
    seconds: f64,
    out: &Path,
) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let cfg = MocapConfig::default();
    let robot = cfg.robot_filter();
    let object = cfg.object_filter();
    let truth = TruthConfig::default();
    let sliding = TruthConfig {
        heading_along_path: false,
        ..TruthConfig::default()
    };
    let with = |f: FilterConfig, p: ProcessModel| FilterConfig { process: p, ..f };
    let mut models = Vec::new();
    for p in [
        ProcessModel::ConstantVelocity,
        ProcessModel::CoordinatedTurn,
        ProcessModel::ConstantAcceleration,
    ] {
        models.push(case(&with(object, p), &truth, "robot figure-eight", runs));
        models.push(case(&with(robot, p), &truth, "robot figure-eight", runs));
        models.push(case(
            &with(object, p),
            &sliding,
            "sliding box figure-eight",
            runs,
        ));
    }
    // The service's robot filter is one of the cases above (its own process model, non-holonomic).
    let main = models
        .iter()
        .find(|m| {
            m.process == robot.process
                && m.nonholonomic == robot.lateral_speed_sigma.is_some()
                && m.truth == "robot figure-eight"
        })
        .context("the robot filter's case is missing")?;
    let (stats, sent, received) = live(mesh, bodies, 120.0, seconds).await?;
    let result = MocapBench {
        velocity_rmse_mm_s: main.velocity_rmse_mm_s,
        yaw_rate_rmse_rad_s: main.yaw_rate_rmse_rad_s,
        lag_frames: main.lag_frames,
        ms_per_frame_p99: stats.ms_per_frame_p99,
        frames_lost: sent.saturating_sub(received),
        position_rmse_mm: main.position_rmse_mm,
        nees: main.nees,
        ms_per_frame_p50: stats.ms_per_frame_p50,
        frames_sent: sent,
        frames_received: received,
        bodies,
        rate_hz: 120.0,
        parse_errors: stats.parse_errors,
        models,
    };
    let traces = [
        (
            error_trace(&with(object, ProcessModel::ConstantVelocity), &truth),
            RED,
            "constant velocity",
        ),
        (
            error_trace(&with(robot, ProcessModel::CoordinatedTurn), &truth),
            GREEN,
            "coordinated turn + non-holonomic",
        ),
        (
            error_trace(&robot, &truth),
            BLUE,
            "constant acceleration + non-holonomic (service default)",
        ),
    ];
    let series: Vec<Series> = traces
        .iter()
        .map(|(p, c, n)| Series {
            points: p.clone(),
            color: *c,
            name: n,
        })
        .collect();
    line_plot(
        &out.join("velocity_error.png"),
        &series,
        (1.0, truth.duration),
        (0.0, 60.0),
        &Labels {
            title: "Robot velocity error of the mocap filter, figure-eight, seed 0 (dropout 12.0-12.3 s)",
            x: "time [s]",
            y: "velocity error, RMS over 0.1 s [mm/s]",
        },
    )?;
    let mut md = String::from("# velocity_error.png\n\nVelocity error of the robot filter on the figure-eight (seed 0, RMS over 0.1 s windows), t = 1..30 s on x, 0..60 mm/s on y, grid every 10 mm/s; the dropout is at 12.0–12.3 s.\n\n");
    for s in &series {
        md.push_str(&format!("- {}: {}\n", color_name(&s.color), s.name));
    }
    std::fs::write(out.join("plot.md"), md)?;
    let text = serde_json::to_string_pretty(&result)?;
    std::fs::write(out.join("bench.json"), &text)?;
    println!("{text}");
    Ok(())
}
