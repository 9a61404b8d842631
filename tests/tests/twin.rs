//! The lab's loop in the twin (issue 46): the simulator as the world behind an OptiTrack Motive
//! stand-in (NatNet over UDP) and a Husky A200 stand-in (rmw_zenoh), the lab stack unchanged
//! against them, every service its own process on a loopback mesh.
//!
//! - One push of `pushctl eval --twin` reaches its goal on the world's truth, with the latency
//!   chain measured (state age from the frame's mid-exposure, cycle start to the command on the
//!   ROS side).
//! - The faults a lab meets, one run: the box occluded for 0.5 s (the UKF predicts, the push goes
//!   on), the robot's body lost for 1 s (the robot stops, then resumes), the mocap stream
//!   stopping (a zero command on the ROS side within 0.5 s).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use push_harness::eval_twin::{lab_io_services, world_services, NatNetPorts};
use push_harness::stack::{ServiceSpec, Stack};
use push_harness::twin::world_robot;
use push_husky_bridge::ros::{self, TwistStamped};
use push_husky_bridge::BridgeConfig;
use push_node::{free_loopback_endpoint, now_ns, MeshArgs, TypedSubscriber};
use push_proto::keys::{self, Stream};
use push_proto::msg;
use push_tests::pushctl;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// One twin at a time: each runs eight processes, and the faults' timing is what is tested.
static ONE_TWIN: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

#[test]
fn a_push_through_the_lab_loop_reaches_the_goal_on_the_worlds_truth() {
    let _one = ONE_TWIN.blocking_lock();
    let dir = std::env::temp_dir().join(format!("push-twin-suite-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let suite = dir.join("twin.toml");
    std::fs::write(
        &suite,
        "name = \"twin-test\"\nruns = 1\nseed = 551\ntime_limit = 40.0\nthresholds = [0.2, 0.1]\ngoals = [[2.5, 0.5]]\nworld = \"lab\"\n\n[initial]\nobject = [0.0, 0.0]\ntheta_o_deg = [-30.0, 30.0]\ntheta_r_deg = [-5.0, 5.0]\ny_r = [-0.24, 0.24]\n",
    )
    .unwrap();
    let r = push_tests::eval("twin", &["--twin", "--suite", suite.to_str().unwrap()]);
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(r["mode"], "twin");
    let run = &r["runs"][0];
    assert_eq!(run["outcome"], "reached", "{run}");
    assert!(run["accuracy_m"].as_f64().unwrap() < 0.1, "{run}");
    let c = &run["cycles"];
    assert!(c["cycles"].as_u64().unwrap() > 50, "{c}");
    // The chain was measured: states carried the frames' mid-exposure, commands reached ROS.
    for link in ["state_age_ms_p99", "to_ros_ms_p99"] {
        let ms = c[link]
            .as_f64()
            .unwrap_or_else(|| panic!("{link} missing: {c}"));
        assert!(ms > 0.0 && ms < 1000.0, "{link} = {ms}");
    }
    // The lockstep run of the same seed sits beside it.
    assert!(r["lockstep"][0]["success_rate"].is_number());
}

/// What the observers heard, each with the time (ns) it arrived.
#[derive(Default)]
struct Heard {
    /// Fault events of the stand-ins: (time, reason).
    faults: Vec<(u64, String)>,
    /// Commands on the A200's cmd_vel: (time, v, ω).
    ros: Vec<(u64, f64, f64)>,
    /// The world's robot: (time, x, v).
    robot: Vec<(u64, f64, f64)>,
}

fn fault_at(h: &Heard, reason: &str) -> u64 {
    h.faults
        .iter()
        .find(|(_, r)| r == reason)
        .map(|(t, _)| *t)
        .unwrap_or_else(|| panic!("no {reason} fault event: {:?}", h.faults))
}

fn ros_between(h: &Heard, from: u64, to: u64) -> Vec<(u64, f64, f64)> {
    h.ros
        .iter()
        .filter(|(t, _, _)| *t >= from && *t <= to)
        .copied()
        .collect()
}

/// `n` milliseconds in nanoseconds.
fn millis(n: u64) -> u64 {
    n * 1_000_000
}

/// Runs the twin (a push to (5, 0) in the lab world) with the stand-ins' settings `twin_toml`
/// until 2 s after the fault `last_fault`; returns what the observers heard and where the
/// services' logs are.
async fn run_twin_until(lab: &str, twin_toml: &str, last_fault: &str) -> (Heard, PathBuf) {
    let world = world_robot(lab);
    let dir = std::env::temp_dir().join(format!("push-twin-{lab}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let twin = dir.join("twin.toml");
    std::fs::write(&twin, twin_toml).unwrap();
    let endpoint = free_loopback_endpoint().unwrap();
    let router = MeshArgs::loopback(lab, "router", std::slice::from_ref(&endpoint), &[])
        .open()
        .await
        .unwrap();
    let flags = |robot: &str| {
        MeshArgs::loopback(robot, "client", &[], std::slice::from_ref(&endpoint)).to_flags()
    };

    // Observers first: the fault events, the world's robot, the ROS side's commands.
    let heard = Arc::new(Mutex::new(Heard::default()));
    let events: TypedSubscriber<msg::EpisodeEvent> =
        TypedSubscriber::declare(&router, keys::stream(&world, Stream::Events))
            .await
            .unwrap();
    let states: TypedSubscriber<msg::PushState> =
        TypedSubscriber::declare(&router, keys::stream(&world, Stream::State))
            .await
            .unwrap();
    let sink = heard.clone();
    let ros_key = BridgeConfig::default()
        .naming()
        .subscribe_key("cmd_vel", "geometry_msgs/msg/TwistStamped")
        .unwrap();
    let _ros = router
        .declare_subscriber(ros_key)
        .callback(move |s| {
            if let Ok(t) = ros::from_cdr::<TwistStamped>(&s.payload().to_bytes()) {
                sink.lock()
                    .unwrap()
                    .ros
                    .push((now_ns(), t.twist.linear.x, t.twist.angular.z));
            }
        })
        .await
        .unwrap();

    let world_arg = Path::new("lab");
    let ports = NatNetPorts::free().unwrap();
    let exe = pushctl();
    let logs = dir.join("logs");
    let mut lab_side: Vec<ServiceSpec> = vec![ServiceSpec::new(
        "mppi",
        &[
            "mppi",
            "--goal",
            "5,0",
            "--model",
            "models/trained/sim-box",
            "--world-limits",
            "lab",
            "--time-limit",
            "60",
            "--seed",
            "3",
        ],
    )];
    lab_side.extend(lab_io_services(Some(world_arg), ports));
    // The world first (its episode, and the faults' clock, starts now), the lab against it.
    let mut world_stack = Stack::spawn(
        &exe,
        &world_services(Some(&twin), Some(world_arg), 3, ports),
        &flags(&world),
        Some(&logs),
    )
    .unwrap();
    world_stack
        .wait_until_up(&router, &world, Duration::from_secs(30))
        .await
        .unwrap();
    let mut lab_stack = Stack::spawn(&exe, &lab_side, &flags(lab), Some(&logs)).unwrap();
    lab_stack
        .wait_until_up(&router, lab, Duration::from_secs(30))
        .await
        .unwrap();

    let until = Instant::now() + Duration::from_secs(25);
    let mut stopped_at = None;
    while Instant::now() < until {
        tokio::select! {
            e = events.recv() => {
                let e = e.unwrap();
                if e.msg.kind == msg::EventKind::Fault as i32 {
                    if e.msg.reason == last_fault {
                        stopped_at = Some(Instant::now());
                    }
                    heard.lock().unwrap().faults.push((now_ns(), e.msg.reason.clone()));
                }
            }
            s = states.recv() => {
                if let Some(r) = s.unwrap().msg.robot {
                    heard.lock().unwrap().robot.push((now_ns(), r.x, r.v));
                }
            }
            _ = tokio::time::sleep(Duration::from_millis(100)) => {}
        }
        if stopped_at.is_some_and(|t| t.elapsed() > Duration::from_secs(2)) {
            break;
        }
    }
    lab_stack.stop().await;
    world_stack.stop().await;
    let _ = router.close().await;
    let h = std::mem::take(&mut *heard.lock().unwrap());
    (h, dir)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_lab_loop_rides_out_occlusions_and_stops_when_the_mocap_stream_does() {
    let _one = ONE_TWIN.lock().await;
    let (h, dir) = run_twin_until(
        "twinfault",
        "[motive]\nocclusions = [{ body = \"object\", start_s = 5.0, duration_s = 0.5 }, { body = \"robot\", start_s = 8.0, duration_s = 1.0 }]\nstop_after_s = 12.0\n",
        "stream_stopped",
    )
    .await;
    let logs_said = format!("service logs in {}", dir.join("logs").display());

    // The box hidden for 0.5 s: the push goes on (the ROS side keeps getting forward commands and
    // the robot keeps moving).
    let (hid, back) = (
        fault_at(&h, "object_occluded"),
        fault_at(&h, "object_tracked"),
    );
    let during = ros_between(&h, hid, back + millis(200));
    assert!(
        !during.is_empty(),
        "no command while the box was hidden; {logs_said}"
    );
    let slowest = during.iter().map(|c| c.1).fold(f64::INFINITY, f64::min);
    assert!(
        slowest > 0.05,
        "the push paused with the box hidden: {slowest} m/s; {logs_said}"
    );

    // The robot lost for 1 s: a zero command goes out before it is back, and the push resumes.
    let (lost, found) = (
        fault_at(&h, "robot_occluded"),
        fault_at(&h, "robot_tracked"),
    );
    let zero = ros_between(&h, lost, found + millis(300))
        .iter()
        .find(|c| c.1 == 0.0 && c.2 == 0.0)
        .map(|c| c.0)
        .unwrap_or_else(|| {
            panic!("the robot was not stopped while its body was lost; {logs_said}")
        });
    let resumed = ros_between(&h, found, found + millis(3000))
        .iter()
        .any(|c| c.1 > 0.1);
    assert!(
        resumed,
        "the push did not resume once the robot was tracked again; {logs_said}"
    );

    // The mocap stream stops: a zero command on the ROS side within 0.5 s, and nothing else after.
    let stop = fault_at(&h, "stream_stopped");
    let first_zero = ros_between(&h, stop, stop + millis(2000))
        .iter()
        .find(|c| c.1 == 0.0 && c.2 == 0.0)
        .map(|c| c.0)
        .unwrap_or_else(|| panic!("no zero command after the stream stopped; {logs_said}"));
    eprintln!(
        "robot lost: zero after {:.0} ms; stream stopped: zero after {:.0} ms",
        (zero - lost) as f64 * 1e-6,
        (first_zero - stop) as f64 * 1e-6
    );
    assert!(
        first_zero - stop <= millis(500),
        "the first zero came {} ms after the stream stopped",
        (first_zero - stop) / millis(1)
    );
    assert!(
        ros_between(&h, first_zero, u64::MAX)
            .iter()
            .all(|c| c.1 == 0.0 && c.2 == 0.0),
        "the robot moved again with no mocap"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_e_stop_stops_the_robot_and_holds_it() {
    let _one = ONE_TWIN.lock().await;
    let (h, dir) = run_twin_until(
        "twinestop",
        "[base]\nestop_after_s = 8.0\n",
        "estop_pressed",
    )
    .await;
    let logs_said = format!("service logs in {}", dir.join("logs").display());
    let pressed = fault_at(&h, "estop_pressed");
    assert!(
        h.robot.iter().any(|r| r.0 < pressed && r.2 > 0.1),
        "the robot never pushed before the e-stop; {logs_said}"
    );
    // The bridge hears the A200's e-stop (10 Hz) and sends zeros; nothing else after them.
    let first_zero = ros_between(&h, pressed, pressed + millis(1000))
        .iter()
        .find(|c| c.1 == 0.0 && c.2 == 0.0)
        .map(|c| c.0)
        .unwrap_or_else(|| panic!("no zero command after the e-stop; {logs_said}"));
    assert!(
        ros_between(&h, first_zero, u64::MAX)
            .iter()
            .all(|c| c.1 == 0.0 && c.2 == 0.0),
        "a command moved the robot under the e-stop"
    );
    // The base holds the wheels: the world's robot is still within 0.5 s and stays so.
    let after: Vec<f64> = h
        .robot
        .iter()
        .filter(|r| r.0 > pressed + millis(500))
        .map(|r| r.2.abs())
        .collect();
    assert!(!after.is_empty(), "no world state after the e-stop");
    let fastest = after.iter().cloned().fold(0.0, f64::max);
    assert!(
        fastest < 0.01,
        "the robot moved at {fastest} m/s under the e-stop; {logs_said}"
    );
    eprintln!(
        "e-stop: first zero on ROS {:.0} ms after it",
        (first_zero - pressed) as f64 * 1e-6
    );
    let _ = std::fs::remove_dir_all(&dir);
}
