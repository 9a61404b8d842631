//! `pushctl launch` starts services as processes on one mesh; `pushctl topics` sees them live.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use push_tests::{endpoint, pushctl, Service};
use std::time::Duration;

#[test]
fn launch_starts_the_simulator_and_topics_lists_it_with_rates() {
    let ep = endpoint();
    let dir = std::env::temp_dir().join(format!("push-launch-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
    let file = dir.join("sim.toml");
    let text = format!("[mesh]\nrobot = \"launchbot\"\nlisten = \"{ep}\"\n\n[[service]]\nname = \"sim\"\ncommand = [\"sim\", \"--clock\", \"realtime\"]\n");
    std::fs::write(&file, text).unwrap_or_else(|e| panic!("{e}"));
    let mut launch = Service::start(&[
        "launch".into(),
        file.display().to_string(),
        "--seconds".into(),
        "12".into(),
    ]);

    // Poll `pushctl topics` until the simulator shows up (process start-up takes a moment).
    let mut report = serde_json::Value::Null;
    for _ in 0..20 {
        std::thread::sleep(Duration::from_millis(500));
        let out = std::process::Command::new(pushctl())
            .args([
                "topics",
                "--json",
                "--seconds",
                "1.5",
                "--mode",
                "client",
                "--connect",
                &ep,
                "--multicast",
                "false",
            ])
            .output()
            .unwrap_or_else(|e| panic!("running pushctl topics: {e}"));
        if !out.status.success() {
            continue;
        }
        report = serde_json::from_slice(&out.stdout).unwrap_or(serde_json::Value::Null);
        let has_sim = report["services"]
            .as_array()
            .is_some_and(|s| s.iter().any(|x| x == "launchbot/sim"));
        if has_sim {
            break;
        }
    }
    let services = report["services"].as_array().cloned().unwrap_or_default();
    assert!(
        services.iter().any(|x| x == "launchbot/sim"),
        "services: {services:?}"
    );
    let streams = report["streams"].as_array().cloned().unwrap_or_default();
    let state = streams
        .iter()
        .find(|s| s["key"] == "push/launchbot/state")
        .unwrap_or_else(|| panic!("no state stream in {streams:?}"));
    assert_eq!(state["message_type"], "push.v1.PushState");
    let rate = state["rate_hz"].as_f64().unwrap_or(0.0);
    assert!(
        rate > 60.0 && rate < 200.0,
        "state rate {rate} Hz (nominal 120)"
    );

    // Ctrl-C (SIGTERM here) stops the launcher and every service it started.
    let status = launch
        .terminate(Duration::from_secs(10))
        .unwrap_or_else(|| panic!("launch did not stop"));
    assert!(status.success(), "{status}");
    let _ = std::fs::remove_dir_all(&dir);
}
