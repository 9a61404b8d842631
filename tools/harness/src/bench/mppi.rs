//! `pushctl bench mppi`: the full MPPI control cycle (sampling, rollout, costs, weights, update)
//! in-process in f32 and bf16 and through the model server on loopback, as the median of
//! interleaved rounds (this machine's timing drifts by up to 2× within minutes: one round is not
//! a figure), with the cycle split into its parts and the network's GFLOP/s beside a GEMM rate
//! measured at the layer's own shape.

use super::{gemm_rate_at, p50_p99, rollout_request, LoopbackModelServer, ModelCase};
use anyhow::{Context, Result};
use push_controller::controller::plan_in_process;
use push_controller::service::scored_rollout_request;
use push_controller::{Mppi, MppiConfig};
use push_models::dataset::{input_features, INPUT_DIM};
use push_models::inference::{Precision, Predictor, PredictorScratch};
use push_models::kinematics::step_robots_period;
use push_models::world::WorldConfig;
use push_models::UnicycleCommand;
use push_proto::msg;
use rayon::prelude::*;
use serde::Serialize;
use std::path::Path;
use std::time::{Duration, Instant};

/// Where one cycle's time goes, each part timed alone on the cycle's own data and thread split,
/// p50 ms.
#[derive(Debug, Clone, Serialize)]
pub struct CycleSplit {
    /// K.
    pub k: usize,
    /// T.
    pub t: usize,
    /// Precision of the network.
    pub precision: Precision,
    /// The whole cycle, timed interleaved with its parts (so it can differ from the case's p50).
    pub cycle_ms: f64,
    /// The cycle's sampling (Eq 4.4): the nominal sequence plus the noise drawn ahead, clamped.
    pub sampling_ms: f64,
    /// Drawing the next cycle's K × T noise, in the idle time after a cycle's command (not part
    /// of the cycle).
    pub drawn_ahead_ms: f64,
    /// The ensemble's predictions (T batched calls per thread).
    pub network_ms: f64,
    /// The robot's kinematics (one period of substeps per sample and step).
    pub kinematics_ms: f64,
    /// The network's input features.
    pub features_ms: f64,
    /// Costs, importance weights and the update of the sequence.
    pub costs_update_ms: f64,
    /// What the parts do not account for (the rollout's bookkeeping: the object's frame
    /// changes, the output arrays).
    pub other_ms: f64,
    /// Turning the cycle's report into its diagnostics message (the shown trajectories every
    /// K/8-th sample, the cost terms) and encoding it, as the controller does every cycle.
    pub diagnostics_ms: f64,
    /// The encoded diagnostics message, bytes.
    pub diagnostics_bytes: usize,
    /// Network FLOPs (2 per multiply-add) over `network_ms`.
    pub network_gflops: f64,
    /// Share of the cycle outside the network.
    pub not_network_share: f64,
}

/// Where a remote cycle's wait for its reply goes, p50 ms over all repetitions.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct RemoteWait {
    /// The server's own time on the query (its reply's `compute_ms`).
    pub server_ms: f64,
    /// The round trip (query sent to reply decoded) less the server's own time.
    pub transport_ms: f64,
}

/// The benchmark's output.
#[derive(Debug, Serialize)]
pub struct MppiBench {
    note: &'static str,
    /// Rounds each case's p50 is the median of.
    rounds: usize,
    /// The idle time before each timed cycle, ms.
    gap_ms: f64,
    /// Kernels used per precision.
    kernels: Vec<(Precision, &'static str)>,
    /// f32 GEMM rate at the hidden layers' shape (K/threads × 128 by 128 × 128, one product per
    /// thread at once, matrixmultiply), the rate the network's GFLOP/s compares with.
    gemm_gflops_at_layer_shape: Vec<(usize, f64)>,
    cases: Vec<ModelCase>,
    /// Per case (in `cases`' order), the p50 over all repetitions of its time less the
    /// in-process f32 cycle of the same repetition, ms.
    over_in_process_f32_ms: Vec<f64>,
    /// Per case (in `cases`' order; remote cases only), where a remote cycle's wait goes, p50 ms:
    /// the server's own time on the query (`compute_ms` of its reply: the draw, the rollout and
    /// the scoring) and the rest of the round trip from the query's send to its decoded reply
    /// (the wire, both sides' encoding and decoding, the hops between threads, the server's
    /// queue).
    remote_wait: Vec<Option<RemoteWait>>,
    splits: Vec<CycleSplit>,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

/// Runs the benchmark; writes nothing (the caller writes bench.json).
pub async fn bench_mppi(
    dir: &Path,
    reps: usize,
    rounds: usize,
    horizons: &[usize],
    ks: &[usize],
    connect: &[String],
    gap: Duration,
) -> Result<MppiBench> {
    let (ensemble, card) =
        push_models::ensemble::load(dir).with_context(|| format!("loading {}", dir.display()))?;
    let world = WorldConfig::default_world();
    let substeps = world.physics.substeps as usize;
    let members = ensemble.members.len();
    let f32p = Predictor::new(&ensemble, Precision::F32);
    let bf16p = Predictor::new(&ensemble, Precision::Bf16);
    let mut predictors = vec![(Precision::F32, &f32p)];
    if bf16p.precision() == Precision::Bf16 {
        predictors.push((Precision::Bf16, &bf16p));
    } else {
        eprintln!("this CPU has no AVX512-BF16: bf16 cases skipped");
    }
    let (robot, object, _) = rollout_request(1, 1);
    let goal = [3.0, 0.0];
    let grid: Vec<(usize, usize)> = horizons
        .iter()
        .flat_map(|&t| ks.iter().map(move |&k| (k, t)))
        .collect();
    let per_round = grid.len() * (predictors.len() + REMOTE_MODES.len());
    let bar = crate::progress::bar((rounds * per_round) as u64, "mppi bench");
    let remote = if connect.is_empty() {
        LoopbackModelServer::start(&ensemble, &card, &world, None).await?
    } else {
        LoopbackModelServer::connect(connect, &card.name).await?
    };
    let key = push_proto::keys::model_rollout(&card.name);
    let new_mppi = |k: usize, t: usize| {
        Mppi::new(
            MppiConfig {
                samples: k,
                horizon: t,
                ..MppiConfig::default()
            },
            world.robot.limits,
            world.push_geometry(),
        )
    };
    // (case index) → p50 of each round, and every sample for the p99.
    let n_cases = per_round;
    let mut round_p50 = vec![Vec::new(); n_cases];
    let mut all = vec![Vec::new(); n_cases];
    let mut wire = vec![None; n_cases];
    // Over in-process f32, per case: each repetition's time less that repetition's in-process
    // f32 cycle, whose time it directly follows (the cases of a repetition run back to back).
    let mut over = vec![Vec::new(); n_cases];
    // (case index) → each repetition's [server, round trip less server] ms (remote cases).
    let mut waits = vec![Vec::new(); n_cases];
    for _ in 0..rounds {
        let mut c = 0;
        for &(k, t) in &grid {
            let mut local: Vec<Mppi> = predictors.iter().map(|_| new_mppi(k, t)).collect();
            let mut distant: Vec<Mppi> = REMOTE_MODES.iter().map(|_| new_mppi(k, t)).collect();
            let cases = local.len() + distant.len();
            let mut times = vec![Vec::with_capacity(reps); cases];
            // Repetition 0 warms up (and sends the scoring context).
            for i in 0..=reps {
                let mut rep = Vec::with_capacity(cases);
                for (mppi, (_, p)) in local.iter_mut().zip(&predictors) {
                    idle(gap).await;
                    let start = Instant::now();
                    std::hint::black_box(plan_in_process(mppi, p, &robot, &object, goal, substeps));
                    rep.push(start.elapsed().as_secs_f64() * 1e3);
                    // The controller's idle time after the command, untimed.
                    mppi.draw_ahead();
                }
                for (j, (mppi, mode)) in distant.iter_mut().zip(REMOTE_MODES).enumerate() {
                    idle(gap).await;
                    let start = Instant::now();
                    let r =
                        remote_cycle(&remote.client, &key, mppi, mode, i, goal, substeps).await?;
                    rep.push(start.elapsed().as_secs_f64() * 1e3);
                    mppi.draw_ahead();
                    wire[c + local.len() + j] = Some([r.query_bytes, r.reply_bytes]);
                    if i > 0 {
                        waits[c + local.len() + j]
                            .push([r.server_ms, r.round_trip_ms - r.server_ms]);
                    }
                }
                if i > 0 {
                    for (j, ms) in rep.iter().enumerate() {
                        times[j].push(*ms);
                        over[c + j].push(ms - rep[0]);
                    }
                }
            }
            for times in times {
                round_p50[c].push(p50_p99(times.clone()).0);
                all[c].extend(times);
                c += 1;
                bar.inc(1);
            }
        }
    }
    remote.stop().await;
    let mut cases = Vec::new();
    let mut over_f32 = Vec::new();
    let mut remote_wait = Vec::new();
    let mut c = 0;
    for &(k, t) in &grid {
        let modes = predictors
            .iter()
            .map(|(pr, _)| (*pr, "in-process"))
            .chain(REMOTE_MODES.iter().map(|m| (Precision::F32, *m)));
        for (precision, mode) in modes {
            cases.push(ModelCase {
                k,
                t,
                members,
                mode,
                precision,
                ms_p50: median(std::mem::take(&mut round_p50[c])),
                ms_p99: p50_p99(std::mem::take(&mut all[c])).1,
                wire_bytes: wire[c],
            });
            over_f32.push(p50_p99(std::mem::take(&mut over[c])).0);
            let w = std::mem::take(&mut waits[c]);
            remote_wait.push((!w.is_empty()).then(|| RemoteWait {
                server_ms: p50_p99(w.iter().map(|w| w[0]).collect()).0,
                transport_ms: p50_p99(w.iter().map(|w| w[1]).collect()).0,
            }));
            c += 1;
        }
    }
    bar.finish_and_clear();
    let mut splits = Vec::new();
    for &(k, t) in &grid {
        for (_, p) in &predictors {
            splits.push(cycle_split(p, new_mppi(k, t), reps, substeps, goal));
        }
    }
    let gemm = ks
        .iter()
        .map(|&k| {
            let rows = push_models::rollout::chunk_rows(k);
            (k, gemm_rate_at([rows, 128, 128]))
        })
        .collect();
    Ok(MppiBench {
        note: "one full control cycle: sampling, rollout (in-process, or one query to a model server running f32: on loopback in this process, or the one --connect reaches), costs, weights, update; remote: the controller's query (the cycle's noise out, scored on the server, K costs back), remote-arrays: the K x T controls out and the K x T x 9 arrays back, scored here; each repetition runs every case of a K and T once, back to back; p50 = median over rounds of each round's p50, p99 over all cycles; over in-process f32 = p50 of each repetition's time less that repetition's in-process f32 cycle; a cycle is timed from its start state to its command, and the next cycle's noise is drawn after it, untimed, as the controller draws it in the idle time after a command; each timed cycle follows an idle gap, as a controller's cycle follows the rest of its period (with none, a cycle meets the threads and caches the case before it left behind)",
        rounds,
        gap_ms: gap.as_secs_f64() * 1e3,
        kernels: predictors.iter().map(|(pr, p)| (*pr, p.kernel_name())).collect(),
        gemm_gflops_at_layer_shape: gemm,
        cases,
        over_in_process_f32_ms: over_f32,
        remote_wait,
        splits,
    })
}

/// The idle time before a cycle (none for a zero gap).
async fn idle(gap: Duration) {
    if !gap.is_zero() {
        tokio::time::sleep(gap).await;
    }
}

/// The remote cases: the controller's query, and the query that ships the arrays.
const REMOTE_MODES: [&str; 2] = ["remote", "remote-arrays"];

/// What one remote cycle measured besides its time.
struct RemoteCycle {
    query_bytes: usize,
    reply_bytes: usize,
    /// From the query's send to its decoded reply, ms.
    round_trip_ms: f64,
    /// The server's own time on it (the reply's `compute_ms`).
    server_ms: f64,
}

/// One remote cycle of `mppi` (sample, query, update) in `mode`: the bytes of the query and the
/// reply, the round trip and the server's time. The scored query sends its scoring context on
/// the first cycle only, as the controller does once the server has it.
async fn remote_cycle(
    client: &push_node::zenoh::Session,
    key: &str,
    mppi: &mut Mppi,
    mode: &str,
    cycle: usize,
    goal: [f64; 2],
    substeps: usize,
) -> Result<RemoteCycle> {
    use prost::Message;
    let (robot, object, _) = rollout_request(1, 1);
    let timeout = Duration::from_secs(5);
    if mode == "remote" {
        // As the controller: the query first, the samples drawn while the server computes.
        mppi.plan_sample(&robot, &object, goal);
        let req = scored_rollout_request(
            mppi,
            &robot,
            &object,
            goal,
            substeps,
            "",
            msg::Header::default(),
            (1, cycle == 0),
        );
        let sent = Instant::now();
        let pending = push_node::send_query(client, key, &req, timeout).await?;
        mppi.draw();
        let reply: msg::RolloutReply = pending.reply().await?;
        let measured = RemoteCycle {
            query_bytes: req.encoded_len(),
            reply_bytes: reply.encoded_len(),
            round_trip_ms: sent.elapsed().as_secs_f64() * 1e3,
            server_ms: reply.compute_ms,
        };
        let t = mppi.config().horizon;
        let scores = push_node::convert::scores_from_reply(reply, t)?;
        if scores.costs.len() != mppi.samples() {
            anyhow::bail!(
                "the server scored {} samples of {}",
                scores.costs.len(),
                mppi.samples()
            );
        }
        std::hint::black_box(mppi.apply(scores));
        return Ok(measured);
    }
    let controls = mppi.sample(&robot, &object, goal).to_vec();
    let req = push_node::convert::rollout_request_to_msg(
        msg::Header::default(),
        "",
        &robot,
        &object,
        &mppi.spec(substeps),
        controls,
    );
    let sent = Instant::now();
    let reply: msg::RolloutReply = push_node::query(client, key, &req, timeout).await?;
    let measured = RemoteCycle {
        query_bytes: req.encoded_len(),
        reply_bytes: reply.encoded_len(),
        round_trip_ms: sent.elapsed().as_secs_f64() * 1e3,
        server_ms: reply.compute_ms,
    };
    let out = push_node::convert::rollout_output_from_msg(reply);
    std::hint::black_box(mppi.update(&object, &out, goal));
    Ok(measured)
}

/// Times the parts of a cycle alone, on the data of a cycle (the samples the controller draws
/// from the benchmark's start state), with the rollout's thread split, interleaved with whole
/// cycles: each repetition times one cycle and then each part once, so that the parts and the
/// cycle they are a share of are measured in the same minutes (this machine's speed drifts; parts
/// timed after the cycles could read 10 % of the cycle off either way).
fn cycle_split(
    predictor: &Predictor,
    mut mppi: Mppi,
    reps: usize,
    substeps: usize,
    goal: [f64; 2],
) -> CycleSplit {
    let (robot, object, _) = rollout_request(1, 1);
    let spec = mppi.spec(substeps);
    let (k, t) = (spec.samples, spec.horizon);
    let rows = push_models::rollout::chunk_rows(k);
    let mut cycler = mppi.clone();
    // Drawn ahead by one part and sampled by the next.
    let sampler = std::cell::RefCell::new(mppi.clone());
    mppi.sample(&robot, &object, goal);
    let controls = mppi.sampled().to_vec();
    let out = push_models::rollout::rollout(predictor, &robot, &object, &controls, &spec);
    let inputs: Vec<f32> = (0..k)
        .flat_map(|i| {
            let c = &controls[i * t * 2..i * t * 2 + 2];
            input_features(
                &robot,
                &object,
                &UnicycleCommand::new(c[0] as f64, c[1] as f64),
            )
        })
        .collect();
    let chunks: Vec<&[f32]> = inputs.chunks(rows * INPUT_DIM).collect();
    let control_chunks: Vec<&[f32]> = controls.chunks(rows * t * 2).collect();
    // The controller whose last draw the rollout `out` is of.
    let scored = mppi.clone();
    // Each part times itself (a part's own set-up, such as the idle-time draw ahead that comes
    // after a cycle's command, is left out of its time).
    let timed = |f: &mut dyn FnMut()| {
        let s = Instant::now();
        f();
        s.elapsed()
    };
    let mut parts: [Box<dyn FnMut() -> Duration + '_>; 7] = [
        Box::new(|| {
            let d = timed(&mut || {
                std::hint::black_box(plan_in_process(
                    &mut cycler,
                    predictor,
                    &robot,
                    &object,
                    goal,
                    substeps,
                ));
            });
            cycler.draw_ahead();
            d
        }),
        // The next cycle's noise, drawn in the idle time after the command.
        Box::new(|| timed(&mut || sampler.borrow_mut().draw_ahead())),
        // The cycle's own sampling: the nominal sequence plus the noise drawn ahead, clamped.
        Box::new(|| {
            timed(&mut || {
                std::hint::black_box(sampler.borrow_mut().sample(&robot, &object, goal).len());
            })
        }),
        Box::new(|| {
            timed(&mut || {
                chunks.par_iter().for_each(|x| {
                    let n = x.len() / INPUT_DIM;
                    let mut buf = PredictorScratch::default();
                    let (mut m, mut v) = (Vec::new(), Vec::new());
                    for _ in 0..t {
                        predictor.predict_batch(x, n, 3, &mut buf, &mut m, &mut v);
                    }
                    std::hint::black_box((m, v));
                })
            })
        }),
        Box::new(|| {
            timed(&mut || {
                control_chunks.par_iter().for_each(|c| {
                    // As the rollout: all of the chunk's robots one step at a time.
                    let n = c.len() / (t * 2);
                    let mut robots = vec![robot; n];
                    let mut cmds = vec![UnicycleCommand::STOP; n];
                    for j in 0..t {
                        for (i, cmd) in cmds.iter_mut().enumerate() {
                            let u = &c[(i * t + j) * 2..(i * t + j) * 2 + 2];
                            *cmd = spec
                                .limits
                                .clamp_command(UnicycleCommand::new(u[0] as f64, u[1] as f64));
                        }
                        step_robots_period(
                            &mut robots,
                            &cmds,
                            &spec.limits,
                            spec.dt,
                            spec.substeps,
                        );
                    }
                    std::hint::black_box(robots);
                })
            })
        }),
        Box::new(|| {
            timed(&mut || {
                control_chunks.par_iter().for_each(|c| {
                    for seq in c.chunks_exact(t * 2) {
                        for u in seq.chunks_exact(2) {
                            let cmd = UnicycleCommand::new(u[0] as f64, u[1] as f64);
                            std::hint::black_box(input_features(&robot, &object, &cmd));
                        }
                    }
                })
            })
        }),
        Box::new(|| {
            let mut m = scored.clone();
            timed(&mut || {
                std::hint::black_box(m.update(&object, &out, goal));
            })
        }),
    ];
    let mut times = vec![Vec::with_capacity(reps); parts.len()];
    for rep in 0..=reps {
        for (part, times) in parts.iter_mut().zip(&mut times) {
            let d = part();
            // The first repetition warms up.
            if rep > 0 {
                times.push(d.as_secs_f64() * 1e3);
            }
        }
    }
    drop(parts);
    let [cycle_ms, drawn_ahead_ms, sampling_ms, network_ms, kinematics_ms, features_ms, costs_update_ms] =
        [0, 1, 2, 3, 4, 5, 6].map(|i| p50_p99(std::mem::take(&mut times[i])).0);
    let report = scored.clone().update(&object, &out, goal);
    let diag = |m: &Mppi| {
        push_controller::service::diagnostics(
            &report,
            m,
            msg::Header::default(),
            cycle_ms,
            &Default::default(),
            push_controller::service::RolloutSource::Local,
        )
    };
    let diagnostics_ms = {
        let times: Vec<f64> = (0..reps)
            .map(|_| {
                let s = Instant::now();
                std::hint::black_box(prost::Message::encode_to_vec(&diag(&scored)));
                s.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        p50_p99(times).0
    };
    let diagnostics_bytes = prost::Message::encoded_len(&diag(&scored));
    let flops = 2.0
        * (predictor.ensemble().macs_per_sample_member()
            * predictor.ensemble().members.len()
            * k
            * t) as f64;
    let parts = sampling_ms + network_ms + kinematics_ms + features_ms + costs_update_ms;
    CycleSplit {
        k,
        t,
        precision: predictor.precision(),
        cycle_ms,
        sampling_ms,
        network_ms,
        kinematics_ms,
        features_ms,
        costs_update_ms,
        drawn_ahead_ms,
        diagnostics_ms,
        diagnostics_bytes,
        other_ms: (cycle_ms - parts).max(0.0),
        network_gflops: flops / (network_ms / 1e3) / 1e9,
        not_network_share: 1.0 - network_ms / cycle_ms,
    }
}

/// The benchmark as a Markdown table.
pub fn markdown(b: &MppiBench) -> String {
    let mut md = format!(
        "# MPPI control cycle\n\n{}; {} rounds, {} ms idle before each cycle.\n\nKernels: {}.\n\n| K | T | mode | precision | p50 ms | p99 ms | over in-process f32 (paired), ms p50 | server ms p50 | round trip less server, ms p50 | query B | reply B |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
        b.note,
        b.rounds,
        b.gap_ms,
        b.kernels
            .iter()
            .map(|(p, k)| format!("{p}: {k}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    for ((c, over), wait) in b
        .cases
        .iter()
        .zip(&b.over_in_process_f32_ms)
        .zip(&b.remote_wait)
    {
        let (over, query, reply) = match c.wire_bytes {
            Some([q, r]) => (format!("{over:+.2}"), q.to_string(), r.to_string()),
            None => Default::default(),
        };
        let (server, transport) = match wait {
            Some(w) => (
                format!("{:.2}", w.server_ms),
                format!("{:.2}", w.transport_ms),
            ),
            None => Default::default(),
        };
        md += &format!(
            "| {} | {} | {} | {} | {:.2} | {:.2} | {over} | {server} | {transport} | {query} | {reply} |\n",
            c.k, c.t, c.mode, c.precision, c.ms_p50, c.ms_p99
        );
    }
    md += "\n## Where the cycle goes (p50 ms, each part timed alone, interleaved with whole cycles)\n\n| K | T | precision | cycle | network | kinematics | features | sampling | costs + update | other | network GFLOP/s | GEMM GFLOP/s at the layer shape | not network | drawn ahead (idle time) | diagnostics ms | diagnostics KB |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
    for s in &b.splits {
        let gemm = b
            .gemm_gflops_at_layer_shape
            .iter()
            .find(|(k, _)| *k == s.k)
            .map_or(f64::NAN, |g| g.1);
        md += &format!(
            "| {} | {} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.0} | {:.0} | {:.0} % | {:.1} | {:.3} | {:.1} |\n",
            s.k,
            s.t,
            s.precision,
            s.cycle_ms,
            s.network_ms,
            s.kinematics_ms,
            s.features_ms,
            s.sampling_ms,
            s.costs_update_ms,
            s.other_ms,
            s.network_gflops,
            gemm,
            100.0 * s.not_network_share,
            s.drawn_ahead_ms,
            s.diagnostics_ms,
            s.diagnostics_bytes as f64 / 1e3
        );
    }
    md
}
