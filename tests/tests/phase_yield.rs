//! Two controllers that share one model server (its own process, on loopback) and tick in phase:
//! held in phase, the one served second waits for the other's query every period; yielding as the
//! controller does ([`PhaseYield`] fed by the server's own `queued_behind_ms`), they spread themselves
//! over the period and each query is served without waiting.
//!
//! Its own test binary: no other test's server competes for the cores while it runs.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use push_controller::deadline::{PhaseYield, YIELD_MIN_SHARE, YIELD_MIN_WAIT_MS};
use push_proto::{keys, msg};
use push_tests::{rollout_query, start_model_server};
use std::time::Duration;

const PERIOD: Duration = Duration::from_millis(100);
const CYCLES: usize = 24;

/// One client's served cycles: its wait behind other queries in the server's queue and its
/// compute time, ms, and its shifts.
struct Run {
    behind_ms: Vec<f64>,
    compute_ms: Vec<f64>,
    shifts: u64,
}

/// Two clients paced at [`PERIOD`], both starting at the same instant, each moving its next cycle
/// by [`PhaseYield`] when `yielding`.
async fn two_clients_in_phase(session: &push_node::zenoh::Session, yielding: bool) -> Vec<Run> {
    let key = keys::model_rollout("sim-box");
    let start = tokio::time::Instant::now() + PERIOD;
    let tasks: Vec<_> = ["a", "b"]
        .into_iter()
        .map(|name| {
            let (session, key) = (session.clone(), key.clone());
            let mut query = rollout_query(256, 20);
            query.client = name.into();
            tokio::spawn(async move {
                let mut phase = PhaseYield::new(yielding);
                let mut ticker = tokio::time::interval_at(start, PERIOD);
                ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
                let mut run = Run {
                    behind_ms: Vec::new(),
                    compute_ms: Vec::new(),
                    shifts: 0,
                };
                for i in 0..CYCLES {
                    let ticked = ticker.tick().await;
                    let reply: msg::RolloutReply =
                        push_node::query(&session, &key, &query, Duration::from_secs(10))
                            .await
                            .unwrap_or_else(|e| panic!("client {name}, cycle {i}: {e}"));
                    assert_eq!(reply.object_mean.len(), 256 * 20 * 3);
                    assert!(
                        (0.0..=reply.queue_ms).contains(&reply.queued_behind_ms),
                        "client {name}, cycle {i}: {} ms behind others of {} ms queued",
                        reply.queued_behind_ms,
                        reply.queue_ms
                    );
                    run.behind_ms.push(reply.queued_behind_ms);
                    run.compute_ms.push(reply.compute_ms);
                    let shift = phase.after_reply(reply.queued_behind_ms, reply.compute_ms, PERIOD);
                    if let Some(shift) = shift {
                        ticker.reset_at(ticked + PERIOD + shift);
                    }
                }
                run.shifts = phase.shifts();
                run
            })
        })
        .collect();
    let mut runs = Vec::new();
    for t in tasks {
        runs.push(t.await.unwrap_or_else(|e| panic!("a client's task: {e}")));
    }
    runs
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The longer of the two clients' waits behind the other, cycle by cycle, over the last half of
/// the run.
fn longer_waits(runs: &[Run]) -> Vec<f64> {
    (CYCLES / 2..CYCLES)
        .map(|i| runs[0].behind_ms[i].max(runs[1].behind_ms[i]))
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn controllers_in_phase_spread_themselves_when_they_yield() {
    let (_server, session) = start_model_server(&[]).await;
    // Warm the server up (its first queries pay for the kernels' set-up).
    for _ in 0..3 {
        let _: msg::RolloutReply = push_node::query(
            &session,
            &keys::model_rollout("sim-box"),
            &rollout_query(256, 20),
            Duration::from_secs(10),
        )
        .await
        .unwrap_or_else(|e| panic!("warm-up query: {e}"));
    }

    let held = two_clients_in_phase(&session, false).await;
    let compute = median(held[0].compute_ms.clone()).max(median(held[1].compute_ms.clone()));
    let threshold = YIELD_MIN_WAIT_MS.max(YIELD_MIN_SHARE * compute);
    let held_wait = median(longer_waits(&held));
    assert_eq!(held[0].shifts + held[1].shifts, 0);
    assert!(
        held_wait >= 0.5 * compute,
        "held in phase, one waits for the other's query: {held_wait:.1} ms, compute {compute:.1} ms"
    );

    let yielding = two_clients_in_phase(&session, true).await;
    let shifts = yielding[0].shifts + yielding[1].shifts;
    assert!(shifts >= 1, "nobody moved");
    let yielded_wait = median(longer_waits(&yielding));
    eprintln!(
        "phase yield: compute {compute:.1} ms; the longer wait of the pair, median of the last {} cycles: held {held_wait:.2} ms, yielding {yielded_wait:.2} ms after {shifts} shifts",
        CYCLES / 2
    );
    assert!(
        yielded_wait < threshold,
        "after yielding neither waits: {yielded_wait:.2} ms (threshold {threshold:.2} ms, {shifts} shifts)"
    );
}
