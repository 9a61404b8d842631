//! `pushctl bench ...`: the benchmarks whose figures go in the notes.
//!
//! - `bench sim`: simulator control steps per second in lockstep, no network, one core.
//! - `bench mesh`: latency of the 120 Hz state stream over Zenoh on loopback.

pub mod bridge;
pub mod logger;
pub mod mocap;
pub mod mppi;
pub mod serve;

use anyhow::{Context, Result};
use indicatif::ProgressBar;
use push_models::world::WorldConfig;
use push_models::{Pose2, UnicycleCommand};
use push_node::{
    free_loopback_endpoint, now_ns, CallbackSubscriber, MeshArgs, Qos, Received, Sequencer,
    TypedPublisher,
};
use push_proto::msg;
use push_sim::physics::robot_pose_in_contact;
use push_sim::Simulator;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Arguments of `pushctl bench`.
#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    #[command(subcommand)]
    pub which: BenchKind,
}

/// The benchmarks.
#[derive(Debug, clap::Subcommand)]
pub enum BenchKind {
    /// Simulator speed in lockstep without network (one core).
    Sim {
        /// Control steps to run.
        #[arg(long, default_value_t = 200_000)]
        steps: u64,
        /// World file (default world when omitted).
        #[arg(long)]
        world: Option<PathBuf>,
        /// Output folder for bench.json.
        #[arg(long, default_value = "out/bench/sim")]
        out: PathBuf,
    },
    /// Ensemble rollout speed, in-process and through the model server on loopback.
    Model {
        /// Model directory.
        #[arg(long, default_value = "models/trained/sim-box")]
        model: PathBuf,
        /// Repetitions per case.
        #[arg(long, default_value_t = 30)]
        reps: usize,
        /// Output folder for bench.json.
        #[arg(long, default_value = "out/bench/model")]
        out: PathBuf,
    },
    /// MPPI control cycle (sampling, rollout, costs, weights) in-process and through the model server.
    Mppi {
        /// Model directory.
        #[arg(long, default_value = "models/trained/sim-box")]
        model: PathBuf,
        /// Repetitions per case.
        #[arg(long, default_value_t = 20)]
        reps: usize,
        /// Horizons T (20: the thesis's and the case; 40: the controller's default).
        #[arg(long, value_delimiter = ',', default_values_t = [20usize, 40])]
        horizons: Vec<usize>,
        /// Rounds of all cases, interleaved; a case's p50 is the median of its rounds' p50s.
        #[arg(long, default_value_t = 3)]
        rounds: usize,
        /// Samples K.
        #[arg(long, value_delimiter = ',', default_values_t = [150usize, 512, 1024, 2048])]
        samples: Vec<usize>,
        /// Query a model server reached through this endpoint (e.g. one in another network
        /// namespace, `scripts/bench-link.sh`) instead of one started in this process.
        #[arg(long)]
        connect: Vec<String>,
        /// Idle time before each timed cycle, ms, as a controller's cycle follows the rest of its
        /// period (0: cycles back to back, each meeting the threads and caches of the case
        /// before it).
        #[arg(long, default_value_t = 5.0)]
        gap_ms: f64,
        /// Output folder for bench.json.
        #[arg(long, default_value = "out/bench/mppi")]
        out: PathBuf,
    },
    /// The model server under load, as its own process: one controller alone, several at the
    /// control period (phases spread; all in phase, held there and yielding), and one under a
    /// flood of concurrent
    /// queries from another client (its cycle, the refusals, the server's memory).
    Serve {
        /// Model directory.
        #[arg(long, default_value = "models/trained/sim-box")]
        model: PathBuf,
        /// Samples K of each controller.
        #[arg(long, default_value_t = 512)]
        samples: usize,
        /// Horizon T.
        #[arg(long, default_value_t = 20)]
        horizon: usize,
        /// Controllers.
        #[arg(long, default_value_t = 4)]
        controllers: usize,
        /// Cycles of each controller per scenario.
        #[arg(long, default_value_t = 100)]
        cycles: usize,
        /// Concurrent queries of each wave of the flood.
        #[arg(long, default_value_t = 200)]
        flood: usize,
        /// The server's precision.
        #[arg(long, default_value = "bf16")]
        precision: push_models::inference::Precision,
        /// Output folder for bench.json and bench.md.
        #[arg(long, default_value = "out/bench/serve")]
        out: PathBuf,
    },
    /// Logger throughput and CPU, and replay timing (logger and replay as their own processes).
    Logger {
        /// Messages of the throughput case.
        #[arg(long, default_value_t = 300_000)]
        messages: u64,
        /// Seconds of the stack-traffic and replay cases.
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Output folder for bench.json (and the recordings).
        #[arg(long, default_value = "out/bench/logger")]
        out: PathBuf,
    },
    /// Planner: full rebuild of the distance map and Voronoi diagram, incremental update after one
    /// scan, and planning (A*, corridor), on square grids of 0.05 m cells.
    Planner {
        /// World whose obstacles are scanned (built-in name or file).
        #[arg(long, default_value = "obstacles-2")]
        world: PathBuf,
        /// Grid sizes (cells a side).
        #[arg(long, value_delimiter = ',', default_values_t = [200usize, 400, 800])]
        grids: Vec<usize>,
        /// Repetitions per case.
        #[arg(long, default_value_t = 40)]
        reps: usize,
        /// Output folder for bench.json.
        #[arg(long, default_value = "out/bench/planner")]
        out: PathBuf,
    },
    /// Mocap: UKF accuracy on a synthetic figure-eight (per process model) and the live pipeline
    /// (NatNet test server → mocap service → Zenoh subscriber, 10 bodies at 120 Hz on loopback).
    Mocap {
        /// Monte-Carlo seeds of the accuracy cases.
        #[arg(long, default_value_t = 10)]
        runs: usize,
        /// Rigid bodies in the live case.
        #[arg(long, default_value_t = 10)]
        bodies: usize,
        /// Seconds of the live case.
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Output folder for bench.json and the plot.
        #[arg(long, default_value = "out/bench/mocap")]
        out: PathBuf,
    },
    /// Husky bridge: command latency to the CDR publication, watchdog timeout and kill -9 of
    /// the controller to the zero on the ROS side (rmw_zenoh on loopback).
    Bridge {
        /// Commands of the latency case (at 50 Hz).
        #[arg(long, default_value_t = 2000)]
        commands: usize,
        /// kill -9 trials.
        #[arg(long, default_value_t = 5)]
        kills: usize,
        /// Output folder for bench.json.
        #[arg(long, default_value = "out/bench/bridge")]
        out: PathBuf,
    },
    /// Latency of the state stream over Zenoh on loopback (two sessions, TCP).
    Mesh {
        /// Publication rate, Hz.
        #[arg(long, default_value_t = 120.0)]
        rate: f64,
        /// Duration, seconds (after a 1 s warm-up).
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Output folder for bench.json.
        #[arg(long, default_value = "out/bench/mesh")]
        out: PathBuf,
    },
}

#[derive(Debug, Serialize)]
struct PlannerCase {
    grid: usize,
    mode: &'static str,
    ms_p50: f64,
    ms_p99: f64,
    /// Queue pops of the distance-map update (rebuild, incremental) per repetition, mean.
    cells_processed: f64,
}

/// `bench planner`: the robot drives through the world in 5 cm steps, scanning at each; the map
/// starts from the scans of the first `reps` poses.
fn bench_planner(world_path: &Path, grids: &[usize], reps: usize, out: &Path) -> Result<()> {
    use push_models::grid::GridGeometry;
    use push_planner::{Planner, PlannerConfig};
    let world =
        WorldConfig::load(world_path).with_context(|| format!("world {}", world_path.display()))?;
    let reps = reps.max(2);
    let mut cases = Vec::new();
    let bar = crate::progress::bar((grids.len() * reps * 3) as u64, "planner cases");
    for &n in grids {
        let half = n as f64 * 0.05 / 2.0;
        let cfg = PlannerConfig {
            grid: GridGeometry {
                resolution: 0.05,
                width: n,
                height: n,
                origin: [2.75 - half, -half],
            },
            ..PlannerConfig::default()
        };
        let mut planner = Planner::new(cfg);
        let mut sim = Simulator::new(world.clone(), 0);
        let pose_at = |k: usize| {
            Pose2::new(
                -0.655 + 0.05 * k as f64,
                -1.2 * (k as f64 / reps as f64),
                -0.3,
            )
        };
        // Warm-up: scans along the way, so the map holds what a robot has seen by mid-push.
        for k in 0..reps {
            sim.reset(0, Some((pose_at(k), Pose2::new(10.0, 10.0, 0.0))));
            let scan = sim.scan();
            planner.integrate_scan(&crate::clutter::scan_rays(&scan, &world), None);
        }
        let (mut rebuild, mut incremental, mut plan) = (Vec::new(), Vec::new(), Vec::new());
        let (mut rebuilt_cells, mut updated_cells) = (0usize, 0usize);
        for k in 0..reps {
            let t = Instant::now();
            rebuilt_cells += planner.rebuild().processed;
            rebuild.push(t.elapsed().as_secs_f64() * 1e3);
            bar.inc(1);
            sim.reset(0, Some((pose_at(reps + k), Pose2::new(10.0, 10.0, 0.0))));
            let scan = sim.scan();
            let t = Instant::now();
            let update = planner.integrate_scan(&crate::clutter::scan_rays(&scan, &world), None);
            incremental.push(t.elapsed().as_secs_f64() * 1e3);
            updated_cells += update.stats.processed;
            bar.inc(1);
            let t = Instant::now();
            let p = planner.plan(push_models::Pose2::new(0.0, 0.0, 0.0), [5.5, 0.0]);
            plan.push(t.elapsed().as_secs_f64() * 1e3);
            std::hint::black_box(p.ok());
            bar.inc(1);
        }
        for (mode, v, cells) in [
            ("rebuild", rebuild, rebuilt_cells),
            ("incremental", incremental, updated_cells),
            ("plan", plan, 0),
        ] {
            let (p50, p99) = p50_p99(v);
            cases.push(PlannerCase {
                grid: n,
                mode,
                ms_p50: p50,
                ms_p99: p99,
                cells_processed: cells as f64 / reps as f64,
            });
        }
    }
    bar.finish_and_clear();
    write_json(
        out,
        &serde_json::json!({ "world": world_path.display().to_string(), "resolution_m": 0.05, "reps": reps, "cases": cases }),
    )
}

fn write_json<T: Serialize>(out: &Path, value: &T) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let path = out.join("bench.json");
    let text = serde_json::to_string_pretty(value)?;
    std::fs::write(&path, &text).with_context(|| format!("writing {}", path.display()))?;
    println!("{text}\nwritten to {}", path.display());
    Ok(())
}

#[derive(Debug, Serialize)]
struct SimBench {
    world: String,
    steps: u64,
    substeps_per_step: u32,
    physics_only: SimRate,
    with_lidar: SimRate,
}

#[derive(Debug, Serialize)]
struct SimRate {
    seconds: f64,
    steps_per_s: f64,
    realtime_factor: f64,
}

/// Runs `steps` control steps of varied pushes with an episode reset every 300 steps.
fn time_sim(world: &WorldConfig, steps: u64, lidar: bool, bar: &ProgressBar) -> SimRate {
    let mut sim = Simulator::new(world.clone(), 0);
    let start = Instant::now();
    let mut checksum = 0.0;
    for k in 0..steps {
        if k % 300 == 0 {
            let object = Pose2::new(0.0, 0.0, ((k / 300) as f64 * 0.37).sin() * 0.5);
            let robot = robot_pose_in_contact(
                world,
                object,
                ((k / 300) as f64 * 0.91).sin() * 0.2,
                object.theta,
            );
            sim.reset(k / 300, Some((robot, object)));
        }
        let phase = (k % 300) as f64 * 0.05;
        sim.step(UnicycleCommand::new(
            0.3 + 0.15 * phase.sin(),
            0.3 * (0.7 * phase).cos(),
        ));
        if lidar && sim.scan_due() {
            checksum += sim.scan().ranges[0].min(1.0) as f64;
        }
        checksum += sim.snapshot().object.pose.x;
        if k % 10_000 == 0 {
            bar.set_position(k);
        }
    }
    let seconds = start.elapsed().as_secs_f64();
    std::hint::black_box(checksum);
    let steps_per_s = steps as f64 / seconds;
    SimRate {
        seconds,
        steps_per_s,
        realtime_factor: steps_per_s * world.physics.control_dt,
    }
}

#[derive(Debug, Serialize)]
struct MeshBench {
    transport: String,
    rate_hz: f64,
    published: u64,
    received: u64,
    payload_bytes: usize,
    latency_us_p50: f64,
    latency_us_p99: f64,
    latency_us_max: f64,
}

fn percentile(values: &mut [f64], p: f64) -> f64 {
    push_models::stats::percentile(values, p).unwrap_or(f64::NAN)
}

/// The state stream's latency on loopback; with `secure`, over mutual TLS between the `sim`
/// identity (publisher) and `operator` (subscriber) with the certificates of that directory.
async fn bench_mesh(
    base: &MeshArgs,
    rate: f64,
    seconds: f64,
    secure: Option<&std::path::Path>,
) -> Result<MeshBench> {
    let plain = free_loopback_endpoint()?;
    let endpoint = if secure.is_some() {
        plain.replacen("tcp/", "tls/", 1)
    } else {
        plain
    };
    let robot = push_proto::keys::DEFAULT_ROBOT;
    // Explicit loopback endpoints; a --zenoh-config given to pushctl applies to both sessions.
    let with_config = |mut m: MeshArgs| {
        let identity = if m.mode.as_deref() == Some("peer") {
            // On the secure mesh the listening side is the router (a peer is refused there).
            if secure.is_some() {
                m.mode = Some("router".into());
            }
            "sim"
        } else {
            "operator"
        };
        let mut m = m.secured(secure, push_node::secure::SecureMode::Tls);
        m.zenoh_config = base.zenoh_config.clone();
        m.identity = secure.map(|_| identity.to_string());
        m
    };
    let pub_session = with_config(MeshArgs::loopback(
        robot,
        "peer",
        std::slice::from_ref(&endpoint),
        &[],
    ))
    .open()
    .await?;
    let sub_session = with_config(MeshArgs::loopback(
        robot,
        "client",
        &[],
        std::slice::from_ref(&endpoint),
    ))
    .open_with_retry(Duration::from_secs(5))
    .await?;
    let key = push_proto::keys::stream("bench", push_proto::keys::Stream::State);
    let publisher: TypedPublisher<msg::PushState> =
        TypedPublisher::declare(&pub_session, key.clone(), Qos::State).await?;
    let warmup = rate as u64;
    let total = warmup + (rate * seconds) as u64;
    let latencies = std::sync::Arc::new(std::sync::Mutex::new(Vec::with_capacity(total as usize)));
    let (done_tx, done_rx) = tokio::sync::oneshot::channel::<()>();
    let done_tx = std::sync::Mutex::new(Some(done_tx));
    let sink = latencies.clone();
    let _subscriber =
        CallbackSubscriber::declare(&sub_session, key, move |r: Received<msg::PushState>| {
            let seq = r.msg.header.as_ref().map_or(0, |h| h.seq);
            let stamp = r.msg.header.as_ref().map_or(0, |h| h.stamp_ns);
            if seq >= warmup {
                if let Ok(mut l) = sink.lock() {
                    l.push(r.received_ns.saturating_sub(stamp) as f64 / 1e3);
                }
            }
            if seq + 1 >= total {
                if let Some(tx) = done_tx.lock().ok().and_then(|mut t| t.take()) {
                    let _ = tx.send(());
                }
            }
        })
        .await?;
    tokio::time::sleep(Duration::from_millis(500)).await;
    let bar = crate::progress::bar(total, "mesh latency");
    let mut seq = Sequencer::default();
    let mut ticker = tokio::time::interval(Duration::from_secs_f64(1.0 / rate));
    let world = WorldConfig::default_world();
    let sim = Simulator::new(world, 0);
    let snap = sim.snapshot();
    let mut payload = 0;
    for k in 0..total {
        ticker.tick().await;
        let header = seq.header(now_ns(), "world");
        let m = push_sim::service::push_state_msg(&snap, 0, header);
        payload = prost::Message::encoded_len(&m);
        publisher.put(&m).await?;
        if k % 60 == 0 {
            bar.set_position(k);
        }
    }
    bar.finish_and_clear();
    let _ = tokio::time::timeout(Duration::from_secs(2), done_rx).await;
    let mut lat = latencies.lock().map(|l| l.clone()).unwrap_or_default();
    lat.sort_by(|a, b| a.total_cmp(b));
    let received = lat.len() as u64;
    let _ = sub_session.close().await;
    let _ = pub_session.close().await;
    Ok(MeshBench {
        transport: format!(
            "zenoh {} loopback ({endpoint}), publisher (a peer; the router on the secure mesh) -> client callback subscriber, two sessions in one process",
            if secure.is_some() { "mutual TLS" } else { "tcp" }
        ),
        rate_hz: rate,
        published: total - warmup,
        received,
        payload_bytes: payload,
        latency_us_p50: percentile(&mut lat, 0.5),
        latency_us_p99: percentile(&mut lat, 0.99),
        latency_us_max: lat.last().copied().unwrap_or(f64::NAN),
    })
}

/// `pushctl bench`
pub async fn run(mesh: &MeshArgs, args: &BenchArgs) -> Result<()> {
    match &args.which {
        BenchKind::Sim { steps, world, out } => {
            let w = WorldConfig::load_or_default(world.as_deref())?;
            let bar = crate::progress::bar(steps * 2, "simulator");
            let physics_only = time_sim(&w, *steps, false, &bar);
            let with_lidar = time_sim(&w, *steps, true, &bar);
            bar.finish_and_clear();
            let result = SimBench {
                world: world
                    .as_ref()
                    .map_or("default".into(), |p| p.display().to_string()),
                steps: *steps,
                substeps_per_step: w.physics.substeps,
                physics_only,
                with_lidar,
            };
            write_json(out, &result)
        }
        BenchKind::Model { model, reps, out } => {
            let result = bench_model(model, *reps, mesh.secure.as_deref()).await?;
            write_json(out, &result)
        }
        BenchKind::Mppi {
            model,
            reps,
            rounds,
            horizons,
            samples,
            connect,
            gap_ms,
            out,
        } => {
            if !(gap_ms.is_finite() && (0.0..=1000.0).contains(gap_ms)) {
                anyhow::bail!("--gap-ms must be between 0 and 1000");
            }
            if horizons.is_empty() || horizons.contains(&0) {
                anyhow::bail!("--horizons needs values > 0");
            }
            if samples.is_empty() || samples.contains(&0) {
                anyhow::bail!("--samples needs values > 0");
            }
            if *rounds == 0 || *reps == 0 {
                anyhow::bail!("--rounds and --reps must be > 0");
            }
            let gap = std::time::Duration::from_secs_f64(gap_ms / 1e3);
            let result =
                mppi::bench_mppi(model, *reps, *rounds, horizons, samples, connect, gap).await?;
            write_json(out, &result)?;
            let md = out.join("bench.md");
            std::fs::write(&md, mppi::markdown(&result))
                .with_context(|| format!("writing {}", md.display()))?;
            println!("written to {}", md.display());
            Ok(())
        }
        BenchKind::Serve {
            model,
            samples,
            horizon,
            controllers,
            cycles,
            flood,
            precision,
            out,
        } => {
            if *samples == 0 || *horizon == 0 || *controllers == 0 || *cycles == 0 {
                anyhow::bail!("--samples, --horizon, --controllers and --cycles must be > 0");
            }
            let result = serve::bench_serve(
                model,
                *samples,
                *horizon,
                *controllers,
                *cycles,
                *flood,
                *precision,
            )
            .await?;
            write_json(out, &result)?;
            let md = out.join("bench.md");
            std::fs::write(&md, serve::markdown(&result))
                .with_context(|| format!("writing {}", md.display()))?;
            print!("{}", serve::markdown(&result));
            Ok(())
        }
        BenchKind::Planner {
            world,
            grids,
            reps,
            out,
        } => {
            if grids.is_empty() || grids.iter().any(|g| *g < 20 || *g > 4000) {
                anyhow::bail!("--grids needs sizes within 20..=4000 cells");
            }
            bench_planner(world, grids, *reps, out)
        }
        BenchKind::Logger {
            messages,
            seconds,
            out,
        } => {
            if *messages == 0 || !(seconds.is_finite() && *seconds > 0.0) {
                anyhow::bail!("--messages and --seconds must be > 0");
            }
            let result = crate::bench::logger::bench_logger(out, *messages, *seconds).await?;
            write_json(out, &result)
        }
        BenchKind::Mocap {
            runs,
            bodies,
            seconds,
            out,
        } => {
            if *runs == 0
                || *bodies == 0
                || seconds.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater)
            {
                anyhow::bail!("--runs, --bodies and --seconds must be positive");
            }
            crate::bench::mocap::run(mesh, *runs, *bodies, *seconds, out).await
        }
        BenchKind::Bridge {
            commands,
            kills,
            out,
        } => {
            if *commands == 0 {
                anyhow::bail!("--commands must be positive");
            }
            crate::bench::bridge::run(mesh, *commands, *kills, out).await
        }
        BenchKind::Mesh { rate, seconds, out } => {
            // With --secure DIR: plain TCP and mutual TLS in the same run, interleaved twice.
            let Some(dir) = mesh.secure.as_deref() else {
                let result = bench_mesh(mesh, *rate, *seconds, None).await?;
                return write_json(out, &result);
            };
            let mut runs = Vec::new();
            for _ in 0..2 {
                runs.push(bench_mesh(mesh, *rate, *seconds, None).await?);
                runs.push(bench_mesh(mesh, *rate, *seconds, Some(dir)).await?);
            }
            for r in &runs {
                println!(
                    "{}: p50 {:.1} us, p99 {:.1} us, {} of {} received",
                    r.transport, r.latency_us_p50, r.latency_us_p99, r.received, r.published
                );
            }
            write_json(out, &runs)
        }
    }
}

#[derive(Debug, Serialize)]
pub(super) struct ModelCase {
    pub(super) k: usize,
    pub(super) t: usize,
    pub(super) members: usize,
    pub(super) mode: &'static str,
    pub(super) precision: push_models::inference::Precision,
    pub(super) ms_p50: f64,
    pub(super) ms_p99: f64,
    /// Bytes of a query and of its reply on the wire (remote cases).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub(super) wire_bytes: Option<[usize; 2]>,
}

#[derive(Debug, Serialize)]
struct ModelBench {
    sgemm_gflops: f64,
    sgemm_note: &'static str,
    /// f32 GEMM rates of the inference kernel and of a reference kernel, at 1024³ and at the
    /// network's layer shape.
    gemm_rates: Vec<GemmRate>,
    ensemble_gflops: f64,
    ensemble_note: &'static str,
    cases: Vec<ModelCase>,
}

pub(super) fn p50_p99(mut v: Vec<f64>) -> (f64, f64) {
    (percentile(&mut v, 0.5), percentile(&mut v, 0.99))
}

/// sgemm throughput of the same kernel the inference uses, one 1024³ product per core at once.
/// One measured f32 GEMM rate.
#[derive(Debug, Serialize)]
struct GemmRate {
    /// Which kernel.
    kernel: &'static str,
    /// m × k by k × n.
    shape: [usize; 3],
    /// Best of the repetitions, GFLOP/s.
    gflops: f64,
    /// How it was run.
    how: &'static str,
}

/// The f32 GEMM rate of matrixmultiply at `[m, k, n]`, one product per rayon thread at once,
/// repeated for tens of milliseconds, best of 5, GFLOP/s.
fn gemm_rate_at([m, k, n]: [usize; 3]) -> f64 {
    use rayon::prelude::*;
    let threads = rayon::current_num_threads().max(1);
    let a = vec![0.5f32; m * k];
    let b = vec![0.25f32; k * n];
    let flops = 2.0 * (m * k * n) as f64;
    let reps = (2e9 / flops).ceil().max(1.0) as usize;
    let mut best = 0.0f64;
    for _ in 0..5 {
        let start = Instant::now();
        (0..threads).into_par_iter().for_each(|_| {
            let mut c = vec![0.0f32; m * n];
            for _ in 0..reps {
                push_models::network::sgemm_checked(m, k, n, &a, &b, &mut c);
            }
            std::hint::black_box(&c);
        });
        let s = start.elapsed().as_secs_f64();
        best = best.max(flops * (reps * threads) as f64 / s / 1e9);
    }
    best
}

/// The f32 GEMM rate of the kernel the inference uses (matrixmultiply: one product per rayon
/// thread at once, as the rollout chunks run) and of candle's CPU matmul (the `gemm` crate, one
/// product at a time on all threads), at 1024³ and at the layer shape 2048 × 128 by 128 × 128:
/// what the network's GFLOP/s should be compared with.
fn gemm_rates() -> Result<Vec<GemmRate>> {
    let threads = rayon::current_num_threads().max(1);
    let mut rates = Vec::new();
    for [m, k, n] in [[1024usize, 1024, 1024], [2048, 128, 128]] {
        let a = vec![0.5f32; m * k];
        let b = vec![0.25f32; k * n];
        let flops = 2.0 * (m * k * n) as f64;
        // Enough products that each timing lasts tens of milliseconds.
        let reps = (2e9 / flops).ceil().max(1.0) as usize;
        rates.push(GemmRate {
            kernel: "matrixmultiply (the portable inference path's)",
            shape: [m, k, n],
            gflops: gemm_rate_at([m, k, n]),
            how: "one product per rayon thread at once",
        });
        let dev = candle_core::Device::Cpu;
        let ta = candle_core::Tensor::from_slice(&a, (m, k), &dev)?;
        let tb = candle_core::Tensor::from_slice(&b, (k, n), &dev)?;
        let mut best = 0.0f64;
        for _ in 0..5 {
            let start = Instant::now();
            for _ in 0..reps * threads {
                std::hint::black_box(ta.matmul(&tb)?);
            }
            let s = start.elapsed().as_secs_f64();
            best = best.max(flops * (reps * threads) as f64 / s / 1e9);
        }
        rates.push(GemmRate {
            kernel: "gemm crate via candle",
            shape: [m, k, n],
            gflops: best,
            how: "one product at a time on all threads (allocates its output)",
        });
    }
    Ok(rates)
}

pub(super) fn rollout_request(
    k: usize,
    t: usize,
) -> (push_models::RobotState, push_models::ObjectState, Vec<f32>) {
    let robot = push_models::RobotState {
        pose: Pose2::new(-0.655, 0.0, 0.0),
        v: 0.2,
        omega: 0.0,
    };
    let object = push_models::ObjectState {
        pose: Pose2::new(0.0, 0.0, 0.0),
        vx: 0.2,
        vy: 0.0,
        omega: 0.0,
    };
    let controls = (0..k * t)
        .flat_map(|i| [0.3f32, 0.2 * ((i % 7) as f32 / 7.0 - 0.5)])
        .collect();
    (robot, object, controls)
}

/// One case of `bench model`: the start states, K × 20 controls and the rollout's physics.
fn model_case(
    k: usize,
    card: &push_models::ensemble::ModelCard,
    world: &WorldConfig,
) -> (
    push_models::RobotState,
    push_models::ObjectState,
    Vec<f32>,
    push_models::rollout::RolloutSpec,
) {
    let t = 20;
    let (robot, object, controls) = rollout_request(k, t);
    let spec = push_models::rollout::RolloutSpec {
        samples: k,
        horizon: t,
        dt: card.dt,
        substeps: world.physics.substeps as usize,
        limits: world.robot.limits,
    };
    (robot, object, controls, spec)
}

async fn bench_model(dir: &Path, reps: usize, secure: Option<&Path>) -> Result<ModelBench> {
    use push_models::rollout::rollout;
    let (ensemble, card) =
        push_models::ensemble::load(dir).with_context(|| format!("loading {}", dir.display()))?;
    let world = WorldConfig::default_world();
    let members = ensemble.members.len();
    let predictor =
        push_models::inference::Predictor::new(&ensemble, push_models::inference::Precision::F32);
    // Measured first, on an idle machine: the rates the network's GFLOP/s is compared with.
    let gemm_rates = gemm_rates()?;
    let sgemm = gemm_rates.first().map_or(0.0, |r| r.gflops);
    let mut cases = Vec::new();
    let mut ensemble_gflops = 0.0;
    let remote_modes = if secure.is_some() { 2 } else { 1 };
    let bar = crate::progress::bar((3 * reps * (1 + remote_modes)) as u64, "model bench");
    for &k in &[150usize, 1024, 2048] {
        let (robot, object, controls, spec) = model_case(k, &card, &world);
        let t = spec.horizon;
        let _ = rollout(&predictor, &robot, &object, &controls, &spec);
        let mut times = Vec::new();
        for _ in 0..reps {
            let start = Instant::now();
            std::hint::black_box(rollout(&predictor, &robot, &object, &controls, &spec));
            times.push(start.elapsed().as_secs_f64() * 1e3);
            bar.inc(1);
        }
        let (p50, p99) = p50_p99(times);
        if k == 1024 {
            // Network FLOPs only (2 per multiply-add), at the median time of the whole rollout.
            ensemble_gflops = 2.0 * (ensemble.macs_per_sample_member() * members * k * t) as f64
                / (p50 / 1e3)
                / 1e9;
        }
        cases.push(ModelCase {
            k,
            t,
            members,
            mode: "in-process",
            precision: push_models::inference::Precision::F32,
            ms_p50: p50,
            ms_p99: p99,
            wire_bytes: None,
        });
    }
    // Remote: the model server on one loopback session, the client on another; with --secure
    // also over mutual TLS, plain and TLS in the same run.
    let modes: Vec<(&'static str, Option<&Path>)> = match secure {
        Some(d) => vec![("remote", None), ("remote-tls", Some(d))],
        None => vec![("remote", None)],
    };
    for (mode, secure_dir) in modes {
        let remote = LoopbackModelServer::start(&ensemble, &card, &world, secure_dir).await?;
        let client = &remote.client;
        let key = push_proto::keys::model_rollout(&card.name);
        for &k in &[150usize, 1024, 2048] {
            let (robot, object, controls, spec) = model_case(k, &card, &world);
            let t = spec.horizon;
            let req = push_node::convert::rollout_request_to_msg(
                msg::Header::default(),
                &card.name,
                &robot,
                &object,
                &spec,
                controls,
            );
            let _: msg::RolloutReply =
                push_node::query(client, &key, &req, Duration::from_secs(5)).await?;
            let mut times = Vec::new();
            for _ in 0..reps {
                let start = Instant::now();
                let _: msg::RolloutReply =
                    push_node::query(client, &key, &req, Duration::from_secs(5)).await?;
                times.push(start.elapsed().as_secs_f64() * 1e3);
                bar.inc(1);
            }
            let (p50, p99) = p50_p99(times);
            cases.push(ModelCase {
                k,
                t,
                members,
                mode,
                precision: push_models::inference::Precision::F32,
                ms_p50: p50,
                ms_p99: p99,
                wire_bytes: None,
            });
        }
        remote.stop().await;
    }
    bar.finish_and_clear();
    Ok(ModelBench {
        sgemm_gflops: sgemm,
        gemm_rates,
        sgemm_note: "matrixmultiply sgemm 1024^3, one product per rayon thread at once, repeated for tens of ms and best of 5 (one product with a fresh output, as measured before, reads a third lower): the kernel the inference uses; gemm_rates has the layer shape and a reference kernel",
        ensemble_gflops,
        ensemble_note: "network FLOPs of the K=1024, T=20 rollout divided by its median wall time (includes kinematics and features)",
        cases,
    })
}

/// A model server on its own loopback session inside this process, and a client session joined
/// to it: the "remote" case of the benchmarks; or only a client session connected to a model
/// server elsewhere (another process, another network namespace).
pub(super) struct LoopbackModelServer {
    pub(super) client: push_node::zenoh::Session,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    server: Option<tokio::task::JoinHandle<Result<(), push_node::NodeError>>>,
}

impl LoopbackModelServer {
    /// With `secure`, the two sessions talk mutual TLS with that directory's certificates (the
    /// server as `model-server`, the client as `mppi`).
    pub(super) async fn start(
        ensemble: &push_models::ensemble::Ensemble,
        card: &push_models::ensemble::ModelCard,
        world: &WorldConfig,
        secure: Option<&Path>,
    ) -> Result<Self> {
        let mut endpoint = free_loopback_endpoint()?;
        if secure.is_some() {
            endpoint = endpoint.replacen("tcp/", "tls/", 1);
        }
        let tls = push_node::secure::SecureMode::Tls;
        // On the secure mesh the server's side is the router (it enforces the policy; a peer
        // is refused there).
        let server_mode = if secure.is_some() { "router" } else { "peer" };
        let node = push_node::Node::start(
            &MeshArgs::loopback("bench", server_mode, std::slice::from_ref(&endpoint), &[])
                .secured(secure, tls),
            "model-server",
        )
        .await?;
        let service = push_model_server::ModelService::new(
            ensemble,
            push_models::inference::Precision::F32,
            card.clone(),
            world.physics.substeps as usize,
            world.robot.limits,
        );
        let (stop, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let server = tokio::spawn(async move {
            let r = push_model_server::serve(&node, service, async {
                let _ = stop_rx.await;
            })
            .await;
            let _ = node.close().await;
            r
        });
        let mut client_mesh =
            MeshArgs::loopback("bench", "client", &[], std::slice::from_ref(&endpoint))
                .secured(secure, tls);
        client_mesh.identity = secure.map(|_| "mppi".to_string());
        let client = client_mesh.open_with_retry(Duration::from_secs(5)).await?;
        Ok(LoopbackModelServer {
            client,
            stop: Some(stop),
            server: Some(server),
        })
    }

    /// A client of the model server `model` reached through `connect` (it must be up).
    pub(super) async fn connect(connect: &[String], model: &str) -> Result<Self> {
        let client = MeshArgs::loopback("bench", "client", &[], connect)
            .open_with_retry(Duration::from_secs(10))
            .await?;
        let key = push_proto::keys::model_info(model);
        let mut up = false;
        for _ in 0..50 {
            let h = push_proto::msg::Header::default();
            if push_node::query::<_, push_proto::msg::ModelInfo>(
                &client,
                &key,
                &h,
                Duration::from_millis(500),
            )
            .await
            .is_ok()
            {
                up = true;
                break;
            }
        }
        if !up {
            anyhow::bail!("no model server {model:?} answers through {connect:?}");
        }
        Ok(LoopbackModelServer {
            client,
            stop: None,
            server: None,
        })
    }

    pub(super) async fn stop(self) {
        if let Some(s) = self.stop {
            let _ = s.send(());
        }
        if let Some(s) = self.server {
            let _ = s.await;
        }
        let _ = self.client.close().await;
    }
}
