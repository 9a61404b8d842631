//! The README's lab set-up on three machines, emulated with three network namespaces: the robot
//! (the simulator, real-time clock), the lab PC (the Zenoh router, the planner and the logger) and
//! the workstation (the model server and the MPPI controller asking it for every rollout). Each
//! machine reaches the lab PC over its own veth link, limited to 1 Gbit/s with tc's token bucket;
//! only the namespaces' own addresses are used. The push must reach its goal with at least 90 % of
//! the controller's cycles served by the model server, as the logger on the lab PC recorded them
//! (measured 2026-12-16: 93.7–97.8 % with all three machines' processes sharing this machine's two
//! cores; the other cycles' replies came later than the wait, some queries waiting 30 ms for a
//! core before the server ran them).
//!
//! The same push then runs on the secure mesh: certificates from `pushctl mesh certs` with the lab
//! PC's two addresses, mutual TLS on both links, the router enforcing the access policy.
//!
//! Needs root and iproute2 (as CI has); without them the test says so and passes.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use push_tests::pushctl;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Runs `program args`, panicking with its output on failure.
fn run(program: &str, args: &[&str]) {
    let out = Command::new(program)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("{program} {args:?}: {e}"));
    assert!(
        out.status.success(),
        "{program} {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn ip(args: &[&str]) {
    run("ip", args)
}

/// `tc args` in namespace `ns`.
fn tc(ns: &str, args: &[&str]) {
    run("tc", &[&["-n", ns], args].concat())
}

/// Three namespaces and the two links, deleted when dropped.
struct Lab {
    robot: String,
    lab: String,
    workstation: String,
    /// The secure mesh's certificates every process joins with, if any.
    secure: Option<std::path::PathBuf>,
}

/// The lab PC's address on the robot's link and on the workstation's.
const LAB_TO_ROBOT: &str = "10.79.1.1";
const LAB_TO_WORKSTATION: &str = "10.79.2.1";

impl Lab {
    fn new() -> Lab {
        let tag = std::process::id() % 100_000;
        let lab = Lab {
            robot: format!("plab-robot-{tag}"),
            lab: format!("plab-lab-{tag}"),
            workstation: format!("plab-ws-{tag}"),
            secure: None,
        };
        for ns in [&lab.robot, &lab.lab, &lab.workstation] {
            ip(&["netns", "add", ns]);
            ip(&["-n", ns, "link", "set", "lo", "up"]);
        }
        // One veth pair per link: (machine ns, its end, its address), lab end and address.
        let links = [
            (&lab.robot, format!("plr{tag}"), "10.79.1.2", LAB_TO_ROBOT),
            (
                &lab.workstation,
                format!("plw{tag}"),
                "10.79.2.2",
                LAB_TO_WORKSTATION,
            ),
        ];
        for (ns, name, addr, lab_addr) in &links {
            let (end, lab_end) = (format!("{name}a"), format!("{name}b"));
            ip(&[
                "link", "add", &end, "type", "veth", "peer", "name", &lab_end,
            ]);
            ip(&["link", "set", &end, "netns", ns]);
            ip(&["link", "set", &lab_end, "netns", &lab.lab]);
            ip(&["-n", ns, "addr", "add", &format!("{addr}/30"), "dev", &end]);
            ip(&[
                "-n",
                &lab.lab,
                "addr",
                "add",
                &format!("{lab_addr}/30"),
                "dev",
                &lab_end,
            ]);
            ip(&["-n", ns, "link", "set", &end, "up"]);
            ip(&["-n", &lab.lab, "link", "set", &lab_end, "up"]);
            // 1 Gbit/s each way, a bucket of 32 KB (a larger message goes at the rate).
            for (n, dev) in [(ns.as_str(), &end), (lab.lab.as_str(), &lab_end)] {
                tc(
                    n,
                    &[
                        "qdisc", "add", "dev", dev, "root", "tbf", "rate", "1gbit", "burst",
                        "32kb", "latency", "50ms",
                    ],
                );
            }
        }
        lab
    }

    /// `pushctl args` inside namespace `ns` (on the secure mesh of `self.secure`, if any), its
    /// log (stderr) written to `<logs>/<name>.log`.
    fn start(&self, name: &'static str, ns: &str, args: &[&str], logs: &std::path::Path) -> Proc {
        let log = log_path(logs, name);
        let log_file = std::fs::File::create(&log)
            .unwrap_or_else(|e| panic!("creating {}: {e}", log.display()));
        let secure: Vec<String> = self
            .secure
            .iter()
            .flat_map(|d| ["--secure".to_string(), d.display().to_string()])
            .collect();
        let child = Command::new("ip")
            .args(["netns", "exec", ns])
            .arg(pushctl())
            .args(args)
            .args(["--robot", "husky0", "--multicast", "false"])
            .args(&secure)
            .env("RUST_BACKTRACE", "1")
            .stdout(Stdio::null())
            .stderr(log_file)
            .spawn()
            .unwrap_or_else(|e| panic!("starting pushctl {args:?} in {ns}: {e}"));
        Proc { name, child }
    }
}

/// A service's process and the name its log goes by.
struct Proc {
    name: &'static str,
    child: Child,
}

fn log_path(logs: &std::path::Path, name: &str) -> std::path::PathBuf {
    logs.join(format!("{name}.log"))
}

impl Drop for Lab {
    fn drop(&mut self) {
        for ns in [&self.robot, &self.lab, &self.workstation] {
            let _ = Command::new("ip").args(["netns", "del", ns]).status();
        }
    }
}

/// SIGTERM, then up to 5 s for the exit (SIGKILL after that).
fn stop(child: &mut Child) {
    let pid = nix::unistd::Pid::from_raw(child.id() as i32);
    let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM);
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(5) {
        if let Ok(Some(_)) = child.try_wait() {
            return;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let _ = child.kill();
    let _ = child.wait();
}

fn can_make_namespaces() -> bool {
    nix::unistd::geteuid().is_root()
        && Command::new("ip")
            .arg("-V")
            .output()
            .is_ok_and(|o| o.status.success())
        && Command::new("tc")
            .arg("-V")
            .output()
            .is_ok_and(|o| o.status.success())
}

#[test]
fn the_lab_set_up_on_three_machines_serves_the_cycles_remotely_and_reaches_the_goal() {
    if !can_make_namespaces() {
        eprintln!("skipped: making network namespaces needs root, ip and tc");
        return;
    }
    // As the README runs it, then on the secure mesh (mutual TLS on both links, the lab PC's
    // router enforcing the policy), one after the other: the namespaces are the same.
    lab_push(None);
    let certs = std::env::temp_dir().join(format!("push-lab-certs-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&certs);
    let made = Command::new(pushctl())
        .args(["mesh", "certs", "--out"])
        .arg(&certs)
        .args(["--host", LAB_TO_ROBOT, "--host", LAB_TO_WORKSTATION])
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(
        made.status.success(),
        "{}",
        String::from_utf8_lossy(&made.stderr)
    );
    lab_push(Some(&certs));
    let _ = std::fs::remove_dir_all(&certs);
}

fn lab_push(secure: Option<&std::path::Path>) {
    let dir = std::env::temp_dir().join(format!("push-lab-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
    let recording = dir.join("lab.mcap");
    let model = push_tests::SIM_BOX_MODEL_DIR;
    let mut lab = Lab::new();
    lab.secure = secure.map(std::path::Path::to_path_buf);
    let scheme = if secure.is_some() { "tls" } else { "tcp" };
    let to_robot_link = format!("{scheme}/{LAB_TO_ROBOT}:7447");
    let to_ws_link = format!("{scheme}/{LAB_TO_WORKSTATION}:7447");
    let (goal, world) = ("7.5,3.5", "obstacles-1");
    let mut children = Vec::new();
    // The lab PC: the logger is the router both links reach; the planner beside it.
    let mut logger = lab.start(
        "logger",
        &lab.lab,
        &[
            "log",
            "record",
            "--out",
            &recording.display().to_string(),
            "--mode",
            "router",
            "--listen",
            &to_robot_link,
            "--listen",
            &to_ws_link,
        ],
        &dir,
    );
    std::thread::sleep(Duration::from_millis(500));
    children.push(lab.start(
        "planner",
        &lab.lab,
        &[
            "planner",
            "--goal",
            goal,
            "--mode",
            "client",
            "--connect",
            &to_robot_link,
        ],
        &dir,
    ));
    // The workstation: the model server and the controller, at their default settings.
    children.push(lab.start(
        "model-server",
        &lab.workstation,
        &[
            "model",
            "serve",
            model,
            "--mode",
            "client",
            "--connect",
            &to_ws_link,
        ],
        &dir,
    ));
    children.push(lab.start(
        "mppi",
        &lab.workstation,
        &[
            "mppi",
            "--goal",
            goal,
            "--remote-model",
            "sim-box",
            "--model",
            model,
            "--time-limit",
            "60",
            "--mode",
            "client",
            "--connect",
            &to_ws_link,
        ],
        &dir,
    ));
    // Everything is up before the robot starts moving.
    std::thread::sleep(Duration::from_secs(3));
    let sim = lab.start(
        "sim",
        &lab.robot,
        &[
            "sim",
            "--clock",
            "realtime",
            "--world",
            world,
            "--mode",
            "client",
            "--connect",
            &to_robot_link,
        ],
        &dir,
    );
    children.insert(0, sim);
    // Until the controller's episode ends in the recording (flushed every second), at most 75 s.
    push_tests::wait_for_episode_end(&recording, Instant::now(), Duration::from_secs(75));
    // A process that ended by itself before the episode did is a failure of its own: say which,
    // and how, with the end of its log.
    let ended_early: Vec<(&str, std::process::ExitStatus)> = children
        .iter_mut()
        .filter_map(|p| Some((p.name, p.child.try_wait().ok()??)))
        .collect();
    // The robot first, the logger last (it records everything and closes the file).
    for p in children.iter_mut() {
        stop(&mut p.child);
    }
    stop(&mut logger.child);
    drop(lab);
    // Each process's panics and errors, and the end of the log of one that ended early.
    for name in children.iter().chain([&logger]).map(|p| p.name) {
        let text = std::fs::read_to_string(log_path(&dir, name)).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        for (i, line) in lines.iter().enumerate() {
            if line.contains("panicked") || line.contains(" ERROR ") {
                let end = (i + 12).min(lines.len());
                eprintln!("{name}: {}", lines[i..end].join("\n  "));
            }
        }
        if ended_early.iter().any(|(n, _)| *n == name) {
            let from = lines.len().saturating_sub(30);
            eprintln!("{name}'s log ends:\n  {}", lines[from..].join("\n  "));
        }
    }
    assert!(
        ended_early.is_empty(),
        "{}",
        ended_early
            .iter()
            .map(|(n, status)| format!("{n} ended early ({status})"))
            .collect::<Vec<_>>()
            .join("; ")
    );
    let info = push_harness::playback::info(&recording).unwrap_or_else(|e| panic!("{e:#}"));
    let cycles = info
        .controller
        .unwrap_or_else(|| panic!("no diagnostics in {info:?}"));
    eprintln!(
        "lab set-up{}: {}",
        if secure.is_some() { " (secure)" } else { "" },
        cycles.line()
    );
    for e in &info.events {
        eprintln!("  {:.1} s {} {} {}", e.t_s, e.kind, e.reason, e.detail);
    }
    assert!(
        info.events
            .iter()
            .any(|e| e.kind == "EVENT_KIND_GOAL_REACHED"),
        "the goal was not reached: {:?}",
        info.events
    );
    assert!(cycles.cycles >= 50, "{}", cycles.line());
    assert!(
        cycles.remote as f64 >= 0.90 * cycles.cycles as f64,
        "served remotely: {}",
        cycles.line()
    );
    let _ = std::fs::remove_dir_all(&dir);
}
