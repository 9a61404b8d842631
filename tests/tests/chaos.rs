//! Chaos, end to end: the stack in real time on one loopback mesh (a bare router from
//! `pushctl launch`, the logger, the planner, the model server, the controller and the
//! simulator, each its own process, all clients of the router), and while it pushes, the model
//! server, the planner, the logger and the router are killed with SIGKILL and started again, one
//! at a time. Each service reconnects by itself, the push still reaches its goal, and the second
//! logger's recording, which spans the router's restart, is readable.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use push_node::MeshArgs;
use push_tests::{endpoint, wait_for_episode_end, Service};
use std::time::{Duration, Instant};

const MODEL: &str = push_tests::SIM_BOX_MODEL_DIR;
const WORLD: &str = "obstacles-1";
const GOAL: &str = "7.5,3.5";

fn args(base: &[&str], flags: &[String]) -> Vec<String> {
    base.iter()
        .map(|s| s.to_string())
        .chain(flags.iter().cloned())
        .collect()
}

#[test]
fn the_push_survives_killed_services_and_a_router_restart() {
    let robot = "chaosbot";
    let ep = endpoint();
    let dir = std::env::temp_dir().join(format!("push-chaos-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // A launch file with no services: a router and nothing else.
    let router_file = dir.join("router.toml");
    std::fs::write(
        &router_file,
        format!("[mesh]\nrobot = \"{robot}\"\nlisten = \"{ep}\"\n"),
    )
    .unwrap();
    let router_args = vec!["launch".to_string(), router_file.display().to_string()];
    let mut router = Service::start(&router_args);
    std::thread::sleep(Duration::from_millis(800));
    let flags = MeshArgs::loopback(robot, "client", &[], std::slice::from_ref(&ep)).to_flags();
    let first_log = dir.join("first.mcap");
    let second_log = dir.join("second.mcap");
    let log_args = |file: &std::path::Path| {
        args(
            &["log", "record", "--out", &file.display().to_string()],
            &flags,
        )
    };
    let mut logger = Service::start(&log_args(&first_log));
    let planner_args = args(&["planner", "--goal", GOAL], &flags);
    let server_args = args(&["model", "serve", MODEL], &flags);
    let mut planner = Service::start(&planner_args);
    let mut server = Service::start(&server_args);
    let _mppi = Service::start(&args(
        &[
            "mppi",
            "--goal",
            GOAL,
            "--remote-model",
            "sim-box",
            "--model",
            MODEL,
            "--time-limit",
            "90",
        ],
        &flags,
    ));
    std::thread::sleep(Duration::from_secs(3));
    let _sim = Service::start(&args(
        &["sim", "--clock", "realtime", "--world", WORLD],
        &flags,
    ));
    let start = Instant::now();
    let at = |s: f64| {
        let due = Duration::from_secs_f64(s);
        if let Some(wait) = due.checked_sub(start.elapsed()) {
            std::thread::sleep(wait);
        }
    };
    // One at a time: down for two seconds each, then started again.
    at(4.0);
    server.kill9();
    at(6.0);
    server = Service::start(&server_args);
    at(9.0);
    planner.kill9();
    at(11.0);
    planner = Service::start(&planner_args);
    at(14.0);
    logger.kill9();
    logger = Service::start(&log_args(&second_log));
    at(18.0);
    router.kill9();
    let router_down = Instant::now();
    at(20.0);
    router = Service::start(&router_args);
    // Until the episode ends in the second recording (flushed every second), at most 100 s.
    wait_for_episode_end(&second_log, start, Duration::from_secs(100));
    let after_restart = router_down.elapsed();
    let _ = logger.terminate(Duration::from_secs(5));
    drop((server, planner, router));
    let info = push_harness::playback::info(&second_log).unwrap_or_else(|e| panic!("{e:#}"));
    for e in &info.events {
        eprintln!("  {:.1} s {} {} {}", e.t_s, e.kind, e.reason, e.detail);
    }
    if let Some(c) = &info.controller {
        eprintln!("chaos: {}", c.line());
    }
    assert!(
        info.events
            .iter()
            .any(|e| e.kind == "EVENT_KIND_GOAL_REACHED"),
        "the goal was not reached: {:?}",
        info.events
    );
    // The second recording goes on after the router came back: its states span the restart.
    assert!(
        info.duration_s > after_restart.as_secs_f64().min(8.0) - 2.0,
        "the recording ends {:.1} s in, the router restarted {:.1} s before the end",
        info.duration_s,
        after_restart.as_secs_f64()
    );
    // The first logger was killed: its file is readable up to its last flush.
    let first = push_harness::playback::info(&first_log).unwrap_or_else(|e| panic!("{e:#}"));
    assert!(first.messages > 100, "{} messages", first.messages);
    let _ = std::fs::remove_dir_all(&dir);
}
