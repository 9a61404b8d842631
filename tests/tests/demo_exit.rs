//! `pushctl demo` is honest about its job (issue 45): a push that runs out of time exits non-zero
//! with its reason on stderr and still writes its result.json; a goal the push cannot have (inside
//! an obstacle, outside the physical envelope) is refused in one line before anything starts.

#![allow(clippy::unwrap_used, clippy::expect_used)]

#[test]
fn a_demo_whose_push_fails_exits_non_zero_with_the_reason() {
    let dir = std::env::temp_dir().join(format!("push-demo-fail-{}", std::process::id()));
    // 1 s is too short for any push to 3 m: the episode ends with a timeout.
    let out = std::process::Command::new(push_tests::pushctl())
        .args(["demo", "--goal", "3,0", "--time-limit", "1", "--model"])
        .arg(push_tests::SIM_BOX_MODEL_DIR)
        .arg("--out")
        .arg(&dir)
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "a failed push exited 0: {stderr}");
    assert!(stderr.contains("the push failed"), "{stderr}");
    let path = dir.join("result.json");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let result: serde_json::Value =
        serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(result["success"], false, "{result}");
    assert!(
        result["verdict"]
            .as_str()
            .unwrap_or("")
            .starts_with("failure"),
        "{result}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_demo_goal_inside_an_obstacle_or_outside_the_envelope_is_refused_before_anything_starts() {
    for (args, why) in [
        (&["--world", "obstacles-2"][..], "inside an obstacle"),
        (&["--goal", "2000,0"][..], "outside the envelope"),
        (&["--goal", "1e308,0"][..], "outside the envelope"),
    ] {
        let dir = std::env::temp_dir().join(format!("push-demo-goal-{}", std::process::id()));
        let started = std::time::Instant::now();
        let out = std::process::Command::new(push_tests::pushctl())
            .arg("demo")
            .args(args)
            .arg("--out")
            .arg(&dir)
            .output()
            .unwrap_or_else(|e| panic!("{e}"));
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{args:?}: {stderr}");
        assert!(stderr.contains(why), "{args:?}: {stderr}");
        assert_eq!(stderr.trim().lines().count(), 1, "one line: {stderr}");
        assert!(!dir.join("logs").exists(), "{args:?}: services started");
        assert!(started.elapsed().as_secs_f64() < 5.0, "{args:?}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}

/// Starts a demo that would push for a minute, reads the services' process ids from its
/// "started ..." line and waits for the push to be under way (the table's first row).
fn demo_under_way(dir: &std::path::Path) -> (std::process::Child, Vec<i32>) {
    use std::io::BufRead;
    let mut child = std::process::Command::new(push_tests::pushctl())
        .args(["demo", "--goal", "3,0", "--time-limit", "60", "--model"])
        .arg(push_tests::SIM_BOX_MODEL_DIR)
        .arg("--out")
        .arg(dir)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap_or_else(|e| panic!("{e}"));
    let stdout = child.stdout.take().unwrap_or_else(|| panic!("no stdout"));
    let mut pids = Vec::new();
    let mut lines = std::io::BufReader::new(stdout).lines();
    for line in lines.by_ref() {
        let line = line.unwrap_or_else(|e| panic!("{e}"));
        if let Some(list) = line.strip_prefix("started ") {
            // "started logger (123), model-server (124), ... (logs in ...)"
            pids = list
                .split('(')
                .filter_map(|p| p.split(')').next()?.trim().parse().ok())
                .collect();
        }
        // A row of the table: "   0.5    0.123 ...".
        if line
            .split_whitespace()
            .next()
            .is_some_and(|t| t.parse::<f64>().is_ok())
        {
            break;
        }
    }
    assert!(pids.len() >= 4, "no services started: {pids:?}");
    // The demo goes on printing: read it to the end, as a terminal would.
    std::thread::spawn(move || lines.for_each(drop));
    (child, pids)
}

/// Whether process `pid` still runs (a zombie waiting for its parent counts as gone).
fn running(pid: i32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(stat) => !stat
            .rsplit(')')
            .next()
            .is_some_and(|rest| rest.trim_start().starts_with('Z')),
        Err(_) => false,
    }
}

/// Waits up to `secs` for every process of `pids` to be gone; those still running.
fn still_running_after(pids: &[i32], secs: f64) -> Vec<i32> {
    let until = std::time::Instant::now() + std::time::Duration::from_secs_f64(secs);
    loop {
        let left: Vec<i32> = pids.iter().copied().filter(|p| running(*p)).collect();
        if left.is_empty() || std::time::Instant::now() > until {
            return left;
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
}

#[test]
fn a_demo_stopped_by_a_signal_stops_every_service_and_says_so() {
    use nix::sys::signal::{kill, Signal};
    use nix::unistd::Pid;
    for signal in [Signal::SIGTERM, Signal::SIGINT] {
        let dir = std::env::temp_dir().join(format!("push-demo-sig-{}", std::process::id()));
        let (mut child, pids) = demo_under_way(&dir);
        kill(Pid::from_raw(child.id() as i32), signal).unwrap_or_else(|e| panic!("{e}"));
        let status = child.wait().unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(status.code(), Some(1), "{signal}: {status}");
        assert_eq!(
            still_running_after(&pids, 1.0),
            Vec::<i32>::new(),
            "{signal}"
        );
        let text = std::fs::read_to_string(dir.join("result.json"))
            .unwrap_or_else(|e| panic!("{signal}: result.json: {e}"));
        assert!(text.contains("interrupted"), "{signal}: {text}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[test]
fn a_demo_killed_outright_leaves_no_service_running() {
    let dir = std::env::temp_dir().join(format!("push-demo-kill-{}", std::process::id()));
    let (mut child, pids) = demo_under_way(&dir);
    child.kill().unwrap_or_else(|e| panic!("{e}"));
    let _ = child.wait();
    // Each service is told (SIGTERM on its parent's death) and stops within its own 3 s.
    assert_eq!(still_running_after(&pids, 8.0), Vec::<i32>::new());
    let _ = std::fs::remove_dir_all(&dir);
}
