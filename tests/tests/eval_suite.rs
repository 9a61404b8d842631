//! `pushctl eval` end to end on the smoke suite: all three methods, the results layout users script
//! against, the per-step traces, and a push that reaches its short goal.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use push_tests::pushctl;

#[test]
fn eval_writes_results_for_every_method() {
    let out = std::env::temp_dir().join(format!("push-eval-{}", std::process::id()));
    let model = push_tests::SIM_BOX_MODEL_DIR;
    let status = std::process::Command::new(pushctl())
        .args([
            "eval",
            "--suite",
            "smoke",
            "--methods",
            "mppi,krivic,sac",
            "--model",
            model,
            "--traces",
            "--out",
        ])
        .arg(&out)
        .stdout(std::process::Stdio::null())
        .status()
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(status.success());
    let text = std::fs::read_to_string(out.join("results.json")).unwrap_or_else(|e| panic!("{e}"));
    let r: serde_json::Value = serde_json::from_str(&text).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(r["suite"], "smoke");
    assert_eq!(r["threshold_m"], 1.0);
    let results = r["results"].as_array().cloned().unwrap_or_default();
    assert_eq!(results.len(), 3);
    for m in &results {
        for key in ["success_rate", "runs"] {
            assert!(m[key].is_number(), "{key} in {m}");
        }
        for key in ["accuracy_m", "time_s", "path_object_m", "path_robot_m"] {
            assert!(
                m[key]["mean"].is_number() && m[key]["std"].is_number(),
                "{key} in {m}"
            );
        }
    }
    let mppi = results
        .iter()
        .find(|m| m["method"] == "mppi")
        .unwrap_or_else(|| panic!("no mppi row"));
    assert_eq!(mppi["success_rate"], 1.0, "{mppi}");
    assert!(mppi["accuracy_m"]["mean"].as_f64().unwrap_or(1.0) < 0.1);
    // The shipped SAC policy on the same seed: it reaches the goal, and the report says which
    // policy it was and how it was trained.
    let sac = results
        .iter()
        .find(|m| m["method"] == "sac")
        .unwrap_or_else(|| panic!("no sac row"));
    assert_eq!(sac["success_rate"], 1.0, "{sac}");
    assert_eq!(r["sac"]["name"], "sac-box");
    assert!(r["sac"]["training"]["env_steps"].as_u64().unwrap_or(0) > 0);
    assert!(std::fs::read_to_string(out.join("results.md"))
        .unwrap_or_default()
        .contains("How the runs ended"));
    assert_eq!(r["runs"].as_array().map(|a| a.len()), Some(3));
    assert!(out.join("results.md").exists() && out.join("mppi_1.5_0.png").exists());
    // Traces: MPPI's carries the cycle's speed limit and the cost terms of its best sample, whose
    // total is the sum of the terms; Krivic's has the poses and commands only.
    let trace = std::fs::read_to_string(out.join("traces/mppi_1.5_0_0.csv"))
        .unwrap_or_else(|e| panic!("{e}"));
    let mut lines = trace.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    assert!(
        header.contains(&"v_max")
            && header.contains(&"cost_corridor_exit")
            && header.last() == Some(&"cost_total"),
        "{header:?}"
    );
    let first: Vec<f64> = lines
        .next()
        .unwrap_or_default()
        .split(',')
        .map(|x| x.parse().unwrap_or(f64::NAN))
        .collect();
    assert_eq!(first.len(), header.len());
    let terms = &first[header
        .iter()
        .position(|h| *h == "cost_velocity")
        .unwrap_or(0)..first.len() - 1];
    let total = first[first.len() - 1];
    assert!(
        total > 0.0 && (terms.iter().sum::<f64>() - total).abs() < 1e-3 * total.max(1.0),
        "{terms:?} vs {total}"
    );
    let krivic = std::fs::read_to_string(out.join("traces/krivic_1.5_0_0.csv"))
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(!krivic.lines().next().unwrap_or_default().contains("cost_"));
    let _ = std::fs::remove_dir_all(&out);
}
