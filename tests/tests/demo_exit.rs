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
