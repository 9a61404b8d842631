//! `pushctl bench serve`: one model server (its own process, as in the lab) and several
//! controllers' cycles. It measures:
//!
//! - one controller alone;
//! - N controllers at the control period with their phases spread over it (as independent
//!   controllers run);
//! - N controllers in phase (every query at once: one cross-client batch each period), once
//!   held there and once yielding as the controller does ([`PhaseYield`]: a query that queued
//!   behind other clients' moves its controller's next cycle later by that wait);
//! - one controller while another client floods the server with concurrent queries (fairness,
//!   refusals at once, and the server's memory before, during and after the burst).
//!
//! Each controller cycle is what the controller runs: sample, the scored query, update.

use super::p50_p99;
use anyhow::{Context, Result};
use push_controller::deadline::PhaseYield;
use push_controller::service::scored_rollout_request;
use push_controller::{Mppi, MppiConfig};
use push_models::inference::Precision;
use push_models::world::WorldConfig;
use push_node::{free_loopback_endpoint, MeshArgs};
use push_proto::msg;
use serde::Serialize;
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The control period the controllers are paced at.
const PERIOD: Duration = Duration::from_millis(100);

/// Cycle times of one controller in one scenario.
#[derive(Debug, Clone, Serialize)]
pub struct ClientTimes {
    /// The scenario.
    pub scenario: String,
    /// Which controller.
    pub client: usize,
    /// Cycles that got a scored reply.
    pub served: usize,
    /// Cycles whose query was refused or not answered in the period.
    pub failed: usize,
    /// Why, by kind: "late" (no reply within the budget), "refused" (the server's "busy"),
    /// "expired" (dropped while queued), "other".
    pub failures: std::collections::BTreeMap<&'static str, usize>,
    /// Cycle time, p50 and p99, ms.
    pub p50_ms: f64,
    /// p99, ms.
    pub p99_ms: f64,
    /// p50 over the alone case's p50.
    pub p50_vs_alone: f64,
    /// Mean queries in the batch this controller's queries were served in.
    pub mean_batch: f64,
    /// Times this controller moved its cycle later, out of other clients' way.
    pub phase_shifts: u64,
}

/// The flood scenario.
#[derive(Debug, Clone, Serialize)]
pub struct FloodResult {
    /// Concurrent queries each wave of the flood sends.
    pub wave: usize,
    /// Flood queries sent in all.
    pub sent: u64,
    /// Flood queries the server refused at once.
    pub refused: u64,
    /// Flood queries served.
    pub served: u64,
    /// Longest wait of a refused flood query for its refusal, ms.
    pub slowest_refusal_ms: f64,
    /// The server's resident memory before the flood, MB.
    pub rss_idle_mb: f64,
    /// Its peak during the flood (sampled every 20 ms), MB.
    pub rss_peak_mb: f64,
    /// 2 s after the flood, MB.
    pub rss_after_mb: f64,
}

/// The benchmark's output.
#[derive(Debug, Serialize)]
pub struct ServeBench {
    note: &'static str,
    k: usize,
    t: usize,
    precision: Precision,
    controllers: usize,
    cycles: usize,
    /// One entry per controller and scenario.
    times: Vec<ClientTimes>,
    flood: FloodResult,
}

/// Resident memory of a process, MB (Linux /proc).
fn rss_mb(pid: u32) -> f64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmRSS:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|kb| kb.parse::<f64>().ok())
        })
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

/// A model server process; killed when dropped.
struct ServerProcess(std::process::Child);

impl Drop for ServerProcess {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// One controller: its session, its MPPI, its client id.
struct Controller {
    session: push_node::zenoh::Session,
    mppi: Mppi,
    client: String,
    first: bool,
    /// Moves the cycle out of other clients' way (as the controller's loop does).
    phase: PhaseYield,
}

/// A served cycle: the batch its query was served in, and how much later the next cycle should
/// start.
struct Served {
    batch: u32,
    shift: Option<Duration>,
}

impl Controller {
    /// One cycle: query, sample (the noise drawn ahead after the last cycle, clamped), update.
    /// The batch it was served in and the phase shift, or the failure.
    async fn cycle(&mut self, key: &str, substeps: usize) -> Result<Served> {
        let (robot, object, _) = super::rollout_request(1, 1);
        let goal = [3.0, 0.0];
        // As the controller: the query first, the samples drawn while the server computes.
        self.mppi.plan_sample(&robot, &object, goal);
        let mut req = scored_rollout_request(
            &mut self.mppi,
            &robot,
            &object,
            goal,
            substeps,
            "",
            msg::Header::default(),
            (1, self.first),
        );
        req.client = self.client.clone();
        req.budget_ms = PERIOD.as_secs_f64() * 1e3 * 0.95;
        let pending = push_node::send_query(&self.session, key, &req, PERIOD.mul_f64(0.95)).await?;
        self.mppi.draw();
        let reply: msg::RolloutReply = pending.reply().await?;
        let (batch, behind_ms, compute_ms) =
            (reply.batch_size, reply.queued_behind_ms, reply.compute_ms);
        let scores = push_node::convert::scores_from_reply(reply, self.mppi.config().horizon)?;
        self.first = false;
        std::hint::black_box(self.mppi.apply(scores));
        let shift = self.phase.after_reply(behind_ms, compute_ms, PERIOD);
        Ok(Served { batch, shift })
    }
}

/// Runs the controllers paced at [`PERIOD`] for `cycles` cycles each, the i-th starting
/// `offset(i)` into the first period, each moving its cycles out of the others' way when
/// `yielding`; the controllers back, and their times.
async fn run_paced(
    ctls: Vec<Controller>,
    key: &str,
    substeps: usize,
    cycles: usize,
    offset: impl Fn(usize) -> Duration,
    yielding: bool,
) -> (Vec<Controller>, Vec<Outcome>) {
    let start = tokio::time::Instant::now() + PERIOD;
    let tasks: Vec<_> = ctls
        .into_iter()
        .enumerate()
        .map(|(i, mut c)| {
            let key = key.to_string();
            let at = start + offset(i);
            c.phase = PhaseYield::new(yielding);
            tokio::spawn(async move {
                let mut ticker = tokio::time::interval_at(at, PERIOD);
                ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
                let (mut times, mut failed, mut batch) =
                    (Vec::new(), std::collections::BTreeMap::new(), 0u64);
                for _ in 0..cycles {
                    let ticked = ticker.tick().await;
                    let s = Instant::now();
                    match c.cycle(&key, substeps).await {
                        Ok(served) => {
                            times.push(s.elapsed().as_secs_f64() * 1e3);
                            batch += served.batch as u64;
                            if let Some(shift) = served.shift {
                                ticker.reset_at(ticked + PERIOD + shift);
                            }
                        }
                        Err(e) => *failed.entry(failure_kind(&e)).or_insert(0) += 1,
                    }
                    // As the controller after its command: the next cycle's noise, untimed.
                    c.mppi.draw_ahead();
                }
                let mean_batch = batch as f64 / times.len().max(1) as f64;
                let shifts = c.phase.shifts();
                (c, (times, failed, mean_batch, shifts))
            })
        })
        .collect();
    let (mut back, mut results) = (Vec::new(), Vec::new());
    for t in tasks {
        // A controller's task only awaits queries: it ends, it does not panic.
        if let Ok((c, r)) = t.await {
            back.push(c);
            results.push(r);
        }
    }
    (back, results)
}

/// One controller's cycle times, failures by kind, mean batch size, phase shifts.
type Outcome = (
    Vec<f64>,
    std::collections::BTreeMap<&'static str, usize>,
    f64,
    u64,
);

/// The kind of a failed cycle.
fn failure_kind(e: &anyhow::Error) -> &'static str {
    let text = e.to_string();
    match e.downcast_ref::<push_node::NodeError>() {
        Some(push_node::NodeError::NoReply { .. }) => "late",
        // Zenoh answers a query nobody replied to in time with an error reply "Timeout".
        Some(push_node::NodeError::ReplyError { detail, .. }) if detail.contains("Timeout") => {
            "late"
        }
        _ if text.contains("busy") => "refused",
        _ if text.contains("expired") => "expired",
        _ => "other",
    }
}

fn times_of(scenario: &str, results: Vec<Outcome>, alone_p50: Option<f64>) -> Vec<ClientTimes> {
    results
        .into_iter()
        .enumerate()
        .map(|(i, (times, failed, mean_batch, phase_shifts))| {
            let served = times.len();
            let (p50, p99) = if times.is_empty() {
                (f64::NAN, f64::NAN)
            } else {
                p50_p99(times)
            };
            ClientTimes {
                scenario: scenario.into(),
                client: i,
                served,
                failed: failed.values().sum(),
                failures: failed,
                p50_ms: p50,
                p99_ms: p99,
                p50_vs_alone: alone_p50.map_or(1.0, |a| p50 / a),
                mean_batch,
                phase_shifts,
            }
        })
        .collect()
}

/// Runs the benchmark.
#[allow(clippy::too_many_arguments)]
pub async fn bench_serve(
    dir: &Path,
    k: usize,
    t: usize,
    controllers: usize,
    cycles: usize,
    wave: usize,
    precision: Precision,
) -> Result<ServeBench> {
    let (_, card) =
        push_models::ensemble::load(dir).with_context(|| format!("loading {}", dir.display()))?;
    let world = WorldConfig::default_world();
    let substeps = world.physics.substeps as usize;
    let exe = std::env::current_exe().context("locating pushctl")?;
    let endpoint = free_loopback_endpoint()?;
    let robot = "bench";
    let server = ServerProcess(
        std::process::Command::new(&exe)
            .args(["model", "serve"])
            .arg(dir)
            .args(["--precision", &precision.to_string()])
            .args(
                MeshArgs::loopback(robot, "peer", std::slice::from_ref(&endpoint), &[]).to_flags(),
            )
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .context("starting the model server")?,
    );
    let pid = server.0.id();
    let key = push_proto::keys::model_rollout(&card.name);
    let mut ctls = Vec::new();
    for i in 0..controllers.max(1) {
        let session = MeshArgs::loopback(robot, "client", &[], std::slice::from_ref(&endpoint))
            .open_with_retry(Duration::from_secs(20))
            .await?;
        let mppi = Mppi::new(
            MppiConfig {
                samples: k,
                horizon: t,
                seed: i as u64,
                ..MppiConfig::default()
            },
            world.robot.limits,
            world.push_geometry(),
        );
        ctls.push(Controller {
            session,
            mppi,
            client: format!("controller-{i}"),
            first: true,
            phase: PhaseYield::new(false),
        });
    }
    // Up: the first controller's query is answered.
    let mut up = false;
    for _ in 0..100 {
        if ctls[0].cycle(&key, substeps).await.is_ok() {
            up = true;
            break;
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    if !up {
        anyhow::bail!("the model server never answered");
    }
    for c in ctls.iter_mut().skip(1) {
        let _ = c.cycle(&key, substeps).await;
    }
    let bar = crate::progress::bar(5, "serve bench");
    let rest = ctls.split_off(1);
    let (first, alone) = run_paced(ctls, &key, substeps, cycles, |_| Duration::ZERO, false).await;
    let mut ctls: Vec<Controller> = first.into_iter().chain(rest).collect();
    let mut times = times_of("alone", alone, None);
    let alone_p50 = times[0].p50_ms;
    bar.inc(1);
    let n = ctls.len() as u32;
    let (back, spread) = run_paced(
        ctls,
        &key,
        substeps,
        cycles,
        |i| PERIOD * i as u32 / n,
        false,
    )
    .await;
    ctls = back;
    times.extend(times_of("spread", spread, Some(alone_p50)));
    bar.inc(1);
    let (back, aligned) = run_paced(ctls, &key, substeps, cycles, |_| Duration::ZERO, false).await;
    ctls = back;
    let controllers = ctls.len();
    times.extend(times_of("in phase", aligned, Some(alone_p50)));
    bar.inc(1);
    let (back, yielding) = run_paced(ctls, &key, substeps, cycles, |_| Duration::ZERO, true).await;
    ctls = back;
    times.extend(times_of("in phase, yielding", yielding, Some(alone_p50)));
    bar.inc(1);

    // The flood: waves of `wave` concurrent K = 512, T = 40 queries with their controls (the
    // largest kind of payload), from one client that sets no budget, while the first
    // controller runs its cycles.
    let rss_idle = rss_mb(pid);
    let flood_session = MeshArgs::loopback(robot, "client", &[], std::slice::from_ref(&endpoint))
        .open_with_retry(Duration::from_secs(20))
        .await?;
    let stop = Arc::new(AtomicBool::new(false));
    let (sent, refused, served) = (
        Arc::new(AtomicU64::new(0)),
        Arc::new(AtomicU64::new(0)),
        Arc::new(AtomicU64::new(0)),
    );
    let slowest_refusal_us = Arc::new(AtomicU64::new(0));
    let flood = tokio::spawn({
        let (stop, sent, refused, served, slowest) = (
            stop.clone(),
            sent.clone(),
            refused.clone(),
            served.clone(),
            slowest_refusal_us.clone(),
        );
        let key = key.clone();
        async move {
            let (r, o, _) = super::rollout_request(512, 40);
            let mut req = push_node::convert::rollout_request_to_msg(
                msg::Header::default(),
                "",
                &r,
                &o,
                &push_models::rollout::RolloutSpec {
                    samples: 512,
                    horizon: 40,
                    dt: 0.1,
                    substeps,
                    limits: world.robot.limits,
                },
                vec![0.1; 512 * 40 * 2],
            );
            req.client = "flood".into();
            let req = Arc::new(req);
            while !stop.load(Ordering::Relaxed) {
                let wave_tasks: Vec<_> = (0..wave)
                    .map(|_| {
                        let (s, req, key) = (flood_session.clone(), req.clone(), key.clone());
                        let (refused, served, slowest) =
                            (refused.clone(), served.clone(), slowest.clone());
                        sent.fetch_add(1, Ordering::Relaxed);
                        tokio::spawn(async move {
                            let t0 = Instant::now();
                            let r: Result<msg::RolloutReply, _> =
                                push_node::query(&s, &key, &*req, Duration::from_secs(30)).await;
                            match r {
                                Ok(_) => served.fetch_add(1, Ordering::Relaxed),
                                Err(_) => {
                                    let us = t0.elapsed().as_micros() as u64;
                                    slowest.fetch_max(us, Ordering::Relaxed);
                                    refused.fetch_add(1, Ordering::Relaxed)
                                }
                            };
                        })
                    })
                    .collect();
                for t in wave_tasks {
                    let _ = t.await;
                }
            }
        }
    });
    let peak = Arc::new(AtomicU64::new(0));
    let sampler = tokio::spawn({
        let (stop, peak) = (stop.clone(), peak.clone());
        async move {
            while !stop.load(Ordering::Relaxed) {
                peak.fetch_max((rss_mb(pid) * 1024.0) as u64, Ordering::Relaxed);
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        }
    });
    tokio::time::sleep(Duration::from_millis(200)).await;
    ctls.truncate(1);
    let (_, under_flood) = run_paced(ctls, &key, substeps, cycles, |_| Duration::ZERO, false).await;
    times.extend(times_of("under flood", under_flood, Some(alone_p50)));
    stop.store(true, Ordering::Relaxed);
    let _ = flood.await;
    let _ = sampler.await;
    tokio::time::sleep(Duration::from_secs(2)).await;
    let rss_after = rss_mb(pid);
    bar.finish_and_clear();
    drop(server);
    Ok(ServeBench {
        note: "controllers paced at 100 ms, each cycle sample + scored query + update against one model server process on loopback; spread: phases spread over the period; in phase: all queries at once, held in phase; in phase, yielding: all start at once and each moves its next cycle later by its query's wait behind other clients (at most half a period, then 5 cycles without moving), as the controller does; under flood: one controller while another client sends waves of concurrent K=512 T=40 queries with their controls and no budget; p50_vs_alone: the scenario's p50 over the alone p50",
        k,
        t,
        precision,
        controllers,
        cycles,
        times,
        flood: FloodResult {
            wave,
            sent: sent.load(Ordering::Relaxed),
            refused: refused.load(Ordering::Relaxed),
            served: served.load(Ordering::Relaxed),
            slowest_refusal_ms: slowest_refusal_us.load(Ordering::Relaxed) as f64 / 1e3,
            rss_idle_mb: rss_idle,
            rss_peak_mb: peak.load(Ordering::Relaxed) as f64 / 1024.0,
            rss_after_mb: rss_after,
        },
    })
}

/// The benchmark as a Markdown table.
pub fn markdown(b: &ServeBench) -> String {
    let mut s = format!(
        "# Model server under load (K = {}, T = {}, {})\n\n| scenario | controller | served | failed (why) | p50 ms | p99 ms | p50 / alone | mean batch | phase shifts |\n|---|---|---|---|---|---|---|---|---|\n",
        b.k, b.t, b.precision
    );
    for t in &b.times {
        s += &format!(
            "| {} | {} | {} | {} {:?} | {:.1} | {:.1} | {:.2} | {:.2} | {} |\n",
            t.scenario,
            t.client,
            t.served,
            t.failed,
            t.failures,
            t.p50_ms,
            t.p99_ms,
            t.p50_vs_alone,
            t.mean_batch,
            t.phase_shifts
        );
    }
    let f = &b.flood;
    s += &format!(
        "\nFlood: waves of {} concurrent queries, {} sent, {} refused at once (slowest refusal {:.1} ms), {} served. Server RSS: {:.1} MB idle, {:.1} MB peak, {:.1} MB 2 s after.\n",
        f.wave, f.sent, f.refused, f.slowest_refusal_ms, f.served, f.rss_idle_mb, f.rss_peak_mb, f.rss_after_mb
    );
    s
}
