//! `pushctl eval --realtime` end to end on the smoke suite: the simulator, the model server and the
//! controller start as their own processes on a loopback mesh, the simulator on its real-time
//! clock; the box reaches its short goal; the run carries the controller's cycles; the report sets
//! the same episode in lockstep beside it; each service's log is kept.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use push_tests::pushctl;

#[test]
fn a_realtime_evaluation_pushes_with_every_service_its_own_process() {
    let out = std::env::temp_dir().join(format!("push-eval-rt-{}", std::process::id()));
    let model = push_tests::SIM_BOX_MODEL_DIR;
    let status = std::process::Command::new(pushctl())
        .args([
            "eval",
            "--suite",
            "smoke",
            "--realtime",
            "--model",
            model,
            "--out",
        ])
        .arg(&out)
        .stdout(std::process::Stdio::null())
        .status()
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(status.success());
    let text = std::fs::read_to_string(out.join("results.json")).unwrap();
    let r: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(r["mode"], "realtime");
    let runs = r["runs"].as_array().cloned().unwrap_or_default();
    assert_eq!(runs.len(), 1, "{runs:?}");
    let run = &runs[0];
    // The smoke goal is 1.5 m away and the success threshold 1 m: the box was pushed, on the
    // bumper, and the controller ended the episode (not the harness's wall-clock limit): within
    // 0.03 m ("reached"), or within 0.15 m and no closer for a second ("stalled"). Real time is
    // not deterministic; which of the two a run ends with varies.
    let outcome = run["outcome"].as_str().unwrap_or_default();
    assert!(matches!(outcome, "reached" | "stalled"), "{run}");
    assert!(run["accuracy_m"].as_f64().unwrap() < 0.15, "{run}");
    assert_eq!(run["success"], true, "{run}");
    assert!(run["path_object_m"].as_f64().unwrap() > 0.5, "{run}");
    // The controller's cycles came from its diagnostics: one a period while it pushed, each
    // rolled out on the model server or in-process.
    let cycles = &run["cycles"];
    let n = cycles["cycles"].as_u64().unwrap();
    let time = run["time_s"].as_f64().unwrap();
    assert!(
        n as f64 >= 0.5 * time / 0.1 && n as f64 <= time / 0.1 + 5.0,
        "{n} cycles in {time} s"
    );
    assert_eq!(
        cycles["remote"].as_u64().unwrap() + cycles["local"].as_u64().unwrap(),
        n
    );
    assert!(cycles["samples_max"].as_u64().unwrap() <= 512, "{cycles}");
    assert!(cycles["cycle_ms_p50"].as_f64().unwrap() > 0.0, "{cycles}");
    // The same episode in lockstep, side by side.
    let lockstep = r["lockstep"].as_array().cloned().unwrap_or_default();
    assert_eq!(lockstep.len(), 1);
    assert_eq!(lockstep[0]["runs"], 1);
    let md = std::fs::read_to_string(out.join("results.md")).unwrap();
    assert!(md.contains("Real time against lockstep"), "{md}");
    // Every run's record was written as it finished, and every service's log is kept.
    let jsonl = std::fs::read_to_string(out.join("realtime/runs.jsonl")).unwrap();
    assert_eq!(jsonl.lines().count(), 1);
    let logs = out.join("realtime/logs/1.5_0_0");
    for service in ["sim", "mppi", "model-server"] {
        assert!(logs.join(format!("{service}.log")).exists(), "{service}");
    }
    assert!(out.join("realtime/mppi.toml").exists());
    let _ = std::fs::remove_dir_all(&out);
}
