//! `pushctl bench logger`: the logger's and the replay's figures.
//!
//! - throughput: small messages published as fast as the publisher can, into the logger service
//!   (its own process, `pushctl log record`) over loopback TCP; published versus recorded;
//! - CPU: the logger process's user + system time while the full stack's traffic (120 Hz state,
//!   10 Hz scan, command and diagnostics of their real sizes) runs for a while;
//! - replay: a recording of 120 Hz states replayed at 1× (`pushctl replay`, its own process) into a
//!   subscriber here: error of each inter-arrival interval against the recorded one; and the same
//!   file at `--speed max`.

use anyhow::{bail, Context, Result};
use push_node::record::{recover_messages, McapRecorder};
use push_node::{free_loopback_endpoint, now_ns, wait_for_service, MeshArgs, Qos, TypedPublisher};
use push_proto::msg;
use serde::Serialize;
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// What `bench logger` reports.
#[derive(Debug, Serialize)]
pub struct LoggerBench {
    /// Small-message throughput case.
    pub throughput: Throughput,
    /// Logger CPU with the full stack's traffic.
    pub stack_cpu: StackCpu,
    /// Replay timing.
    pub replay: ReplayTiming,
    /// SIGKILL during recording.
    pub crash: Crash,
}

/// Crash case.
#[derive(Debug, Serialize)]
pub struct Crash {
    /// Messages published (200 Hz) before the kill.
    pub published: u64,
    /// Messages `recover` reads from the killed logger's file.
    pub recovered: u64,
    /// How long before the kill the first lost message was published, ms (0: nothing lost).
    pub lost_ms: f64,
}

/// Throughput case.
#[derive(Debug, Serialize)]
pub struct Throughput {
    /// Messages published.
    pub published: u64,
    /// Messages in the file.
    pub recorded: u64,
    /// Payload bytes per message.
    pub payload_bytes: usize,
    /// Publish rate achieved, messages/s.
    pub publish_rate: f64,
}

/// CPU case.
#[derive(Debug, Serialize)]
pub struct StackCpu {
    /// Seconds of traffic.
    pub seconds: f64,
    /// Messages published.
    pub published: u64,
    /// Messages in the file.
    pub recorded: u64,
    /// Logger process CPU (user + system) over wall time, percent of one core.
    pub cpu_percent_of_one_core: f64,
}

/// Replay case.
#[derive(Debug, Serialize)]
pub struct ReplayTiming {
    /// Messages in the recording.
    pub messages: u64,
    /// |arrival interval − recorded interval| at 1×, ms, p50.
    pub interval_error_ms_p50: f64,
    /// The same, p99.
    pub interval_error_ms_p99: f64,
    /// Messages received at 1×.
    pub received_1x: u64,
    /// Recording duration over replay duration with `--speed max`.
    pub speed_max_factor: f64,
    /// Messages received at `--speed max`.
    pub received_max: u64,
}

fn logger_process(
    exe: &Path,
    endpoint: &str,
    robot: &str,
    out: &Path,
) -> Result<std::process::Child> {
    std::process::Command::new(exe)
        .args(["log", "record", "--out"])
        .arg(out)
        .args(MeshArgs::loopback(robot, "client", &[], &[endpoint.to_string()]).to_flags())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .context("starting the logger")
}

/// A mesh session here and the logger process joined to it, recording `file`, once its
/// subscriptions are up.
async fn start_logger(
    exe: &Path,
    robot: &str,
    file: &Path,
) -> Result<(push_node::zenoh::Session, std::process::Child)> {
    let endpoint = free_loopback_endpoint()?;
    let session = MeshArgs::loopback(robot, "peer", std::slice::from_ref(&endpoint), &[])
        .open()
        .await?;
    let mut child = logger_process(exe, &endpoint, robot, file)?;
    if !wait_for_service(&session, robot, "logger", Duration::from_secs(20)).await {
        let _ = child.kill();
        bail!("logger did not come up");
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    Ok((session, child))
}

fn stop(child: &mut std::process::Child) -> Result<()> {
    let pid = nix::unistd::Pid::from_raw(child.id() as i32);
    let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM);
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(20) {
        if child.try_wait()?.is_some() {
            return Ok(());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = child.kill();
    bail!("the logger did not stop within 20 s")
}

/// User + system CPU seconds of a process (Linux /proc).
fn cpu_seconds(pid: u32) -> Result<f64> {
    let stat =
        std::fs::read_to_string(format!("/proc/{pid}/stat")).context("reading /proc/<pid>/stat")?;
    let after = stat
        .rsplit_once(')')
        .map(|(_, r)| r)
        .context("malformed /proc stat")?;
    let f: Vec<&str> = after.split_whitespace().collect();
    let ticks = |i: usize| {
        f.get(i)
            .and_then(|v| v.parse::<f64>().ok())
            .context("malformed /proc stat")
    };
    // Fields after the command: state is 0, utime 11, stime 12 (clock ticks, 100 per second).
    Ok((ticks(11)? + ticks(12)?) / 100.0)
}

fn count_recorded(path: &Path) -> Result<u64> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    Ok(recover_messages(&bytes).messages.len() as u64)
}

async fn throughput(exe: &Path, dir: &Path, messages: u64) -> Result<Throughput> {
    let robot = "benchlog";
    let file = dir.join("throughput.mcap");
    let (session, mut child) = start_logger(exe, robot, &file).await?;
    let publisher: TypedPublisher<msg::VelocityCommand> = TypedPublisher::declare(
        &session,
        push_proto::keys::stream(robot, push_proto::keys::Stream::CmdVel),
        Qos::Reliable,
    )
    .await?;
    let sample = msg::VelocityCommand {
        header: Some(msg::Header {
            stamp_ns: 1,
            seq: 1,
            frame_id: "robot".into(),
        }),
        v: 0.3,
        omega: 0.1,
    };
    let payload_bytes = prost::Message::encoded_len(&sample);
    let start = Instant::now();
    for i in 0..messages {
        let m = msg::VelocityCommand {
            header: Some(msg::Header {
                stamp_ns: now_ns(),
                seq: i,
                frame_id: "robot".into(),
            }),
            ..sample.clone()
        };
        publisher.put(&m).await?;
    }
    let publish_rate = messages as f64 / start.elapsed().as_secs_f64();
    tokio::time::sleep(Duration::from_secs(2)).await;
    stop(&mut child)?;
    let _ = session.close().await;
    Ok(Throughput {
        published: messages,
        recorded: count_recorded(&file)?,
        payload_bytes,
        publish_rate,
    })
}

async fn stack_cpu(exe: &Path, dir: &Path, seconds: f64) -> Result<StackCpu> {
    let robot = "benchstack";
    let file = dir.join("stack.mcap");
    let (session, mut child) = start_logger(exe, robot, &file).await?;
    use push_proto::keys::Stream;
    let key = |s| push_proto::keys::stream(robot, s);
    let state: TypedPublisher<msg::PushState> =
        TypedPublisher::declare(&session, key(Stream::State), Qos::State).await?;
    let scan: TypedPublisher<msg::LaserScan> =
        TypedPublisher::declare(&session, key(Stream::Scan), Qos::Bulk).await?;
    let cmd: TypedPublisher<msg::VelocityCommand> =
        TypedPublisher::declare(&session, key(Stream::CmdVel), Qos::Control).await?;
    let diag: TypedPublisher<msg::ControllerDiagnostics> =
        TypedPublisher::declare(&session, key(Stream::MppiDiag), Qos::Bulk).await?;
    let h = || {
        Some(msg::Header {
            stamp_ns: now_ns(),
            seq: 0,
            frame_id: "world".into(),
        })
    };
    let scan_msg = msg::LaserScan {
        header: h(),
        ranges: vec![4.2; 360],
        angle_min: -std::f32::consts::PI,
        angle_increment: std::f32::consts::PI / 180.0,
        range_min: 0.1,
        range_max: 10.0,
        ..Default::default()
    };
    // Diagnostics as the MPPI service sends them: chosen + 8 sampled trajectories (T = 30, the
    // horizon when the README's logger figures were measured; the default is 40 now).
    let traj = msg::Trajectory2D {
        robot: vec![
            msg::Pose2D {
                x: 1.0,
                y: 0.5,
                theta: 0.1
            };
            30
        ],
        object: vec![
            msg::Pose2D {
                x: 1.6,
                y: 0.5,
                theta: 0.1
            };
            30
        ],
        cost: 0.0,
        weight: 0.0,
        sample: 0,
    };
    let diag_msg = msg::ControllerDiagnostics {
        header: h(),
        controller: "mppi".into(),
        chosen: Some(traj.clone()),
        samples: vec![traj; 8],
        cycle_ms: 35.0,
        ..Default::default()
    };
    let cpu0 = cpu_seconds(child.id())?;
    let start = Instant::now();
    let mut ticker = tokio::time::interval(Duration::from_secs_f64(1.0 / 120.0));
    let (mut n, mut published) = (0u64, 0u64);
    while start.elapsed().as_secs_f64() < seconds {
        ticker.tick().await;
        state
            .put(&msg::PushState {
                header: h(),
                robot: Some(msg::RobotState::default()),
                object: Some(msg::ObjectState::default()),
                contact: None,
                episode: 1,
            })
            .await?;
        published += 1;
        if n % 12 == 0 {
            scan.put(&msg::LaserScan {
                header: h(),
                ..scan_msg.clone()
            })
            .await?;
            cmd.put(&msg::VelocityCommand {
                header: h(),
                v: 0.3,
                omega: 0.0,
            })
            .await?;
            diag.put(&msg::ControllerDiagnostics {
                header: h(),
                ..diag_msg.clone()
            })
            .await?;
            published += 3;
        }
        n += 1;
    }
    let wall = start.elapsed().as_secs_f64();
    let cpu = cpu_seconds(child.id())? - cpu0;
    tokio::time::sleep(Duration::from_millis(500)).await;
    stop(&mut child)?;
    let _ = session.close().await;
    Ok(StackCpu {
        seconds: wall,
        published,
        recorded: count_recorded(&file)?,
        cpu_percent_of_one_core: 100.0 * cpu / wall,
    })
}

/// Receives everything on `key` with arrival times; returns them after `pushctl replay` ends.
async fn replay_into(exe: &Path, file: &Path, speed: &str, robot: &str) -> Result<Vec<u64>> {
    let endpoint = free_loopback_endpoint()?;
    let session = MeshArgs::loopback(robot, "peer", std::slice::from_ref(&endpoint), &[])
        .open()
        .await?;
    let arrivals: Arc<Mutex<Vec<u64>>> = Arc::new(Mutex::new(Vec::new()));
    let sink = arrivals.clone();
    // A raw subscriber: the timing of arrival is what is measured, not the payload.
    let _sub = session
        .declare_subscriber(push_proto::keys::stream(
            robot,
            push_proto::keys::Stream::State,
        ))
        .callback(move |_sample| {
            let t = now_ns();
            if let Ok(mut a) = sink.lock() {
                a.push(t);
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("declaring the replay subscriber: {e}"))?;
    let status = tokio::process::Command::new(exe)
        .arg("replay")
        .arg(file)
        .args(["--speed", speed])
        .args(MeshArgs::loopback(robot, "client", &[], std::slice::from_ref(&endpoint)).to_flags())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status()
        .await?;
    if !status.success() {
        bail!("pushctl replay --speed {speed} failed");
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let _ = session.close().await;
    let out = arrivals.lock().map(|a| a.clone()).unwrap_or_default();
    Ok(out)
}

async fn replay_timing(exe: &Path, dir: &Path, seconds: f64) -> Result<ReplayTiming> {
    let robot = "benchreplay";
    let file = dir.join("replay.mcap");
    let n = (seconds * 120.0) as u64;
    {
        let mut rec = McapRecorder::create(&file)?;
        for i in 0..n {
            // 120 Hz with the jitter a real recording has (±1 ms, deterministic).
            let t = 1_000_000_000 + i * 8_333_333 + (i * 7919 % 2_000_000);
            let m = msg::PushState {
                header: Some(msg::Header {
                    stamp_ns: t,
                    seq: i,
                    frame_id: "world".into(),
                }),
                robot: Some(msg::RobotState::default()),
                object: Some(msg::ObjectState::default()),
                contact: None,
                episode: 1,
            };
            rec.write(
                &push_proto::keys::stream(robot, push_proto::keys::Stream::State),
                &m,
                t,
                t,
            )?;
        }
        rec.finish()?;
    }
    let recorded: Vec<u64> = (0..n)
        .map(|i| 1_000_000_000 + i * 8_333_333 + (i * 7919 % 2_000_000))
        .collect();
    let at_1x = replay_into(exe, &file, "1", robot).await?;
    let mut errors: Vec<f64> = at_1x
        .windows(2)
        .zip(recorded.windows(2))
        .map(|(a, r)| ((a[1] - a[0]) as f64 - (r[1] - r[0]) as f64).abs() * 1e-6)
        .collect();
    errors.sort_by(|a, b| a.total_cmp(b));
    let pct = |p: f64| {
        errors
            .get(((errors.len() as f64 - 1.0) * p).round() as usize)
            .copied()
            .unwrap_or(f64::NAN)
    };
    let at_max = replay_into(exe, &file, "max", robot).await?;
    let span = |v: &[u64]| v.last().zip(v.first()).map_or(0.0, |(l, f)| (l - f) as f64);
    let speed_max_factor = span(&recorded) / span(&at_max).max(1.0);
    Ok(ReplayTiming {
        messages: n,
        interval_error_ms_p50: pct(0.5),
        interval_error_ms_p99: pct(0.99),
        received_1x: at_1x.len() as u64,
        speed_max_factor,
        received_max: at_max.len() as u64,
    })
}

async fn crash(exe: &Path, dir: &Path) -> Result<Crash> {
    let robot = "benchcrash";
    let file = dir.join("crash.mcap");
    let (session, mut child) = start_logger(exe, robot, &file).await?;
    let publisher: TypedPublisher<msg::Goal> = TypedPublisher::declare(
        &session,
        push_proto::keys::stream(robot, push_proto::keys::Stream::Goal),
        Qos::Reliable,
    )
    .await?;
    let mut sent = Vec::new();
    let start = Instant::now();
    let mut ticker = tokio::time::interval(Duration::from_millis(5));
    while start.elapsed() < Duration::from_secs(3) {
        ticker.tick().await;
        publisher
            .put(&msg::Goal {
                header: None,
                x: sent.len() as f64,
                y: 0.0,
                tolerance: 0.0,
            })
            .await?;
        sent.push(Instant::now());
    }
    let killed = Instant::now();
    child.kill()?;
    let _ = child.wait();
    let _ = session.close().await;
    let recovered = count_recorded(&file)?;
    let lost_ms = sent
        .get(recovered as usize)
        .map_or(0.0, |t| killed.duration_since(*t).as_secs_f64() * 1e3);
    Ok(Crash {
        published: sent.len() as u64,
        recovered,
        lost_ms,
    })
}

/// Runs the cases.
pub async fn bench_logger(out: &Path, messages: u64, seconds: f64) -> Result<LoggerBench> {
    let exe = std::env::current_exe().context("locating pushctl")?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    eprintln!("throughput: {messages} messages ...");
    let throughput = throughput(&exe, out, messages).await?;
    eprintln!("stack traffic for {seconds} s ...");
    let stack_cpu = stack_cpu(&exe, out, seconds).await?;
    eprintln!("replay of {seconds} s of 120 Hz states ...");
    let replay = replay_timing(&exe, out, seconds).await?;
    eprintln!("SIGKILL during recording ...");
    let crash = crash(&exe, out).await?;
    Ok(LoggerBench {
        throughput,
        stack_cpu,
        replay,
        crash,
    })
}
